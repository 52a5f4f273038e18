"""A static HTML report of the lake with PNG plots: logs, trajectories, runs, closed loop."""

from pipelines.report.build import ReportSummary, build_report
from pipelines.report.errors import ReportError
from pipelines.report.stats import Ate, SensorStats, ate_translation, false_stretches, sensor_stats

__all__ = [
    "Ate",
    "ReportError",
    "ReportSummary",
    "SensorStats",
    "ate_translation",
    "build_report",
    "false_stretches",
    "sensor_stats",
]
