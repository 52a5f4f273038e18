"""Errors of the odometry stage, each naming the log, table or field at fault."""

from __future__ import annotations

__all__ = ["OdometryError"]


class OdometryError(Exception):
    """A log cannot be processed (missing IMU, missing downward frames, bad calibration...)."""
