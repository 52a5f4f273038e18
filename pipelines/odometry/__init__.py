"""Odometry stage: downward-camera VO, sonar scale and a gtsam factor graph -> `vo`, `poses`."""

from pipelines.odometry.config import GraphConfig, OdometryConfig, ScaleConfig, VOConfig
from pipelines.odometry.errors import OdometryError
from pipelines.odometry.run import LogResult, OdometrySummary, run_odometry

__all__ = [
    "GraphConfig",
    "LogResult",
    "OdometryConfig",
    "OdometryError",
    "OdometrySummary",
    "ScaleConfig",
    "VOConfig",
    "run_odometry",
]
