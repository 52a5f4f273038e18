"""Prefect flows over the stages: per stage, end to end, scheduled, on threads or Dask.

Tasks are thin wrappers over the stage entry points, cached by content (a log's SHA-256, the
stage config and the code version) and passing ids and paths, never DataFrames.
"""

from pipelines.flows import _env  # noqa: F401  (before Prefect is imported)
from pipelines.flows.config import PipelineConfig, load_pipeline_config
from pipelines.flows.errors import (
    ConfigError,
    FlowError,
    InboxError,
    StageFailedError,
    StageUnavailableError,
)
from pipelines.flows.ingest import ingest_flow
from pipelines.flows.odometry import odometry_flow
from pipelines.flows.pipeline import pipeline_flow, run_pipeline
from pipelines.flows.relabel import relabel_flow
from pipelines.flows.runtime import FlowReport, Outcome, make_task_runner
from pipelines.flows.tasks import StageResult
from pipelines.flows.train import evaluate_flow, train_flow

__all__ = [
    "ConfigError",
    "FlowError",
    "FlowReport",
    "InboxError",
    "Outcome",
    "PipelineConfig",
    "StageFailedError",
    "StageResult",
    "StageUnavailableError",
    "evaluate_flow",
    "ingest_flow",
    "load_pipeline_config",
    "make_task_runner",
    "odometry_flow",
    "pipeline_flow",
    "relabel_flow",
    "run_pipeline",
    "train_flow",
]
