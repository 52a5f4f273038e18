"""Prefect defaults for this project, applied before Prefect is imported (env wins if set).

The embedded server can take a while to start on a busy 2-core machine, and the machines
these run on have no route out (no analytics or telemetry).
"""

from __future__ import annotations

import os

__all__ = ["apply_prefect_defaults"]

_DEFAULTS = {
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120",
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "PREFECT_CLOUD_ENABLE_ORCHESTRATION_TELEMETRY": "false",
    "DO_NOT_TRACK": "1",
    "PREFECT_LOGGING_LEVEL": "WARNING",
}


def apply_prefect_defaults() -> None:
    """Set the project's Prefect defaults in the environment where they are unset."""
    for k, v in _DEFAULTS.items():
        os.environ.setdefault(k, v)


apply_prefect_defaults()
