"""Errors of the orchestration layer, each naming the log, stage or option at fault."""

from __future__ import annotations

__all__ = ["FlowError", "StageUnavailableError", "StageFailedError", "InboxError", "ConfigError"]


class FlowError(Exception):
    """Base of every error the flows raise on bad input or a failed stage."""


class StageUnavailableError(FlowError):
    """A stage's package or entry point is not installed (names the module and function)."""


class StageFailedError(FlowError):
    """A stage ran and reported failure for one item (names the stage, log and reason)."""


class InboxError(FlowError):
    """The inbox folder is missing or unreadable."""


class ConfigError(FlowError):
    """A pipeline config (preset or override) is invalid; names the field."""
