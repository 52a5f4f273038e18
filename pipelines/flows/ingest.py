"""The ingest flow: every log in a folder (or the given files) into the lake, one task each."""

from __future__ import annotations

from typing import Any

from prefect import flow

from pipelines.flows.config import PipelineConfig
from pipelines.flows.fanout import run_log_stages
from pipelines.flows.inbox import scan_inbox
from pipelines.flows.runtime import FlowReport, publish_artifact, state_dir_for
from storage import Lake

__all__ = ["ingest_flow"]


@flow(name="nav2goal-ingest")
def ingest_flow(
    inbox: str,
    lake: str,
    state_dir: str | None = None,
    config: dict[str, Any] | None = None,
    runner: str = "threads",
) -> FlowReport:
    """Ingest the inbox's logs (cached by each log's SHA-256, the config and the code)."""
    cfg = PipelineConfig.model_validate(config or {})
    state = state_dir_for(lake, state_dir)
    logs = scan_inbox(inbox, cache=state / "inbox-hashes.json")
    report = FlowReport("ingest", Lake(lake).root)
    report.outcomes = run_log_stages(logs, lake, str(state), cfg, runner=runner, through="ingest")
    publish_artifact(report)
    return report
