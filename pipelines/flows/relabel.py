"""The relabel flow: samples, hindsight goals and the split over the lake's smoothed logs."""

from __future__ import annotations

from typing import Any

from prefect import flow

from pipelines.flows import keys
from pipelines.flows.config import PipelineConfig
from pipelines.flows.runtime import (
    FlowReport,
    collect,
    publish_artifact,
    state_dir_for,
    with_storage,
)
from pipelines.flows.tasks import relabel_task
from storage import Lake

__all__ = ["relabel_flow"]


@flow(name="nav2goal-relabel")
def relabel_flow(
    lake: str, state_dir: str | None = None, config: dict[str, Any] | None = None
) -> FlowReport:
    """One relabel task over every log with poses, keyed on their odometry results."""
    cfg = PipelineConfig.model_validate(config or {})
    lk = Lake(lake)
    state = state_dir_for(lake, state_dir)
    ds = {i: keys.upstream_key(lk, "odometry", i, ("poses",)) for i in lk.keys("poses")}
    rcfg = cfg.relabel_config()
    rkey = keys.stage_key("relabel", sorted(ds.items()), rcfg)
    ids = sorted(ds)
    t = with_storage(relabel_task, state)
    report = FlowReport("relabel", lk.root)
    report.outcomes = collect([("relabel", "all", t.submit(lake, ids, len(ids), rkey, rcfg))])
    publish_artifact(report)
    return report
