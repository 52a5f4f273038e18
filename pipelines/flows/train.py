"""The train and evaluate flows: one training run on the lake's relabelled data, and its
evaluation (offline metrics, calibration, closed loop)."""

from __future__ import annotations

from pathlib import Path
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
from pipelines.flows.tasks import evaluate_task, train_task
from storage import Lake

__all__ = ["train_flow", "evaluate_flow"]


def _relabel_key(lk: Lake) -> str:
    return keys.upstream_key(lk, "relabel", "all", ("samples", "goals"))


@flow(name="nav2goal-train")
def train_flow(
    lake: str,
    out_dir: str,
    state_dir: str | None = None,
    preset: str = "demo",
    config: dict[str, Any] | None = None,
) -> FlowReport:
    """Train with the preset (cached on the relabel result, the config and the code)."""
    cfg = PipelineConfig.model_validate({**(config or {}), "preset": preset})
    lk = Lake(lake)
    state = state_dir_for(lake, state_dir)
    tcfg = cfg.train_config()
    key = keys.stage_key("train", _relabel_key(lk), tcfg)
    t = with_storage(train_task, state)
    report = FlowReport("train", lk.root)
    report.outcomes = collect([("train", preset, t.submit(lake, out_dir, preset, key, tcfg))])
    publish_artifact(report)
    return report


@flow(name="nav2goal-evaluate")
def evaluate_flow(lake: str, run_dir: str, state_dir: str | None = None) -> FlowReport:
    """Evaluate one trained run (cached on the run's directory contents and the code)."""
    lk = Lake(lake)
    state = state_dir_for(lake, state_dir)
    rd = Path(run_dir)
    files = sorted(
        p
        for p in rd.rglob("*")
        if p.is_file() and (p.name == "config.json" or p.suffix in (".safetensors", ".pt"))
    )
    content = [(str(p.relative_to(rd)), keys.file_sha256(p)) for p in files]
    key = keys.stage_key("evaluate", content, {}, code=("train", "closedloop"))
    t = with_storage(evaluate_task, state)
    report = FlowReport("evaluate", lk.root)
    report.outcomes = collect([("evaluate", rd.name, t.submit(lake, str(rd), rd.name, key))])
    publish_artifact(report)
    return report
