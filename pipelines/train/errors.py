"""Errors of the train stage; each names the run, table, file or field that is wrong."""

from __future__ import annotations

__all__ = ["TrainError", "ConfigError", "DataError", "CheckpointError", "PolicyError"]


class TrainError(Exception):
    """Base class of the train stage's errors (the CLI prints them as one line)."""


class ConfigError(TrainError):
    """A config file or value is invalid (names the file and field)."""


class DataError(TrainError):
    """The lake lacks what training needs (names the table, log, split or column)."""


class CheckpointError(TrainError):
    """A checkpoint or run directory cannot be read safely (names the file)."""


class PolicyError(TrainError):
    """A policy was called with inputs it cannot use (names the argument)."""
