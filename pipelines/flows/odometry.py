"""The odometry flow: smooth the trajectory of every ingested log (or the given ones)."""

from __future__ import annotations

from typing import Any

from prefect import flow

from pipelines.flows.config import PipelineConfig
from pipelines.flows.fanout import run_log_stages
from pipelines.flows.runtime import FlowReport, publish_artifact, state_dir_for
from storage import Lake

__all__ = ["odometry_flow"]


@flow(name="nav2goal-odometry")
def odometry_flow(
    lake: str,
    log_ids: list[str] | None = None,
    state_dir: str | None = None,
    config: dict[str, Any] | None = None,
    runner: str = "threads",
) -> FlowReport:
    """One odometry task per log, keyed on the log's ingest result, config and code."""
    cfg = PipelineConfig.model_validate(config or {})
    lk = Lake(lake)
    ids = log_ids if log_ids is not None else lk.keys("logs")
    state = state_dir_for(lake, state_dir)
    report = FlowReport("odometry", lk.root)
    report.outcomes = run_log_stages([], lake, str(state), cfg, runner=runner, odometry_logs=ids)
    publish_artifact(report)
    return report
