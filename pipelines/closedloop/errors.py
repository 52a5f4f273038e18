"""Errors of the closed-loop stage, each naming what is wrong (policy, run, log, field)."""

from __future__ import annotations

__all__ = [
    "ClosedLoopError",
    "ConfigError",
    "ExperimentError",
    "MissionError",
    "PolicyError",
    "ReplayError",
    "SimulatorUnavailableError",
]


class ClosedLoopError(Exception):
    """Base of every closed-loop error."""


class ConfigError(ClosedLoopError, ValueError):
    """A configuration value is invalid (the message names the field)."""


class PolicyError(ClosedLoopError):
    """A policy cannot be built or returned a malformed distribution."""


class ExperimentError(ClosedLoopError):
    """A stage the experiment runs failed (the message names the stage and the lake or log)."""


class MissionError(ClosedLoopError):
    """No mission can be built from the lake (too few poses, no segment long enough)."""


class ReplayError(ClosedLoopError):
    """The lake lacks what a Replay environment needs (frames, poses of a log)."""


class SimulatorUnavailableError(ClosedLoopError):
    """The simulator package (pipelines.sim) does not provide what the Reef env needs."""
