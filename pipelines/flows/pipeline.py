"""The end-to-end flow: every new log in the inbox through every stage, then training and
evaluation on what changed. A re-run with nothing new does no stage work (every task is
Cached or reused from the lake's ledger); a changed stage config recomputes exactly the
tasks whose keys depend on it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prefect import flow

from pipelines.flows import keys, ledger
from pipelines.flows.config import PipelineConfig
from pipelines.flows.errors import ConfigError
from pipelines.flows.fanout import Through, run_log_stages
from pipelines.flows.inbox import scan_inbox
from pipelines.flows.runtime import (
    FlowReport,
    Outcome,
    collect,
    publish_artifact,
    state_dir_for,
    with_storage,
)
from pipelines.flows.stages import has_stage
from pipelines.flows.tasks import evaluate_task, relabel_task, train_task
from storage import Lake

__all__ = ["UNTIL", "pipeline_flow", "run_pipeline", "downstream"]

#: the stages in data-flow order (``until`` names the last one run)
UNTIL = ("ingest", "odometry", "relabel", "train", "evaluate")


def _dataset(lake: Lake, outcomes: list[Outcome]) -> dict[str, str]:
    """log_id -> odometry key of every log with current poses: this run's and the lake's."""
    ds = {o.item: o.result.key for o in outcomes if o.stage == "odometry" and o.result}
    failed = {o.item for o in outcomes if not o.ok}
    for log_id in lake.keys("poses"):
        if log_id not in ds and log_id not in failed:
            entry = ledger.lookup(lake, "odometry", log_id)
            if entry is not None:
                ds[log_id] = entry.key
    return ds


def downstream(
    lake: str,
    state: Path,
    config: PipelineConfig,
    dataset: dict[str, str],
    runs_dir: str,
    *,
    until: str = "evaluate",
) -> list[Outcome]:
    """Relabel over ``dataset`` (log_id -> odometry key), train, evaluate: the stages that
    exist, each one task keyed on the one before."""
    out: list[Outcome] = []
    if not dataset or not has_stage("relabel"):
        return out
    rcfg = config.relabel_config()
    rkey = keys.stage_key("relabel", sorted(dataset.items()), rcfg)
    rel = with_storage(relabel_task, state)
    ids = sorted(dataset)
    out += collect([("relabel", "all", rel.submit(lake, ids, len(ids), rkey, rcfg))])
    if not out[-1].ok or until == "relabel" or not has_stage("train"):
        return out
    tcfg = config.train_config()
    tkey = keys.stage_key("train", rkey, tcfg)
    tr = with_storage(train_task, state)
    out += collect([("train", config.preset, tr.submit(lake, runs_dir, config.preset, tkey, tcfg))])
    trained = out[-1].result
    if trained is None or until == "train" or not has_stage("evaluate"):
        return out
    run_id = str(trained.summary.get("run_id", ""))
    run_dir = str(trained.summary.get("run_dir") or Path(runs_dir) / run_id)
    ekey = keys.stage_key("evaluate", tkey, config.evaluate_config(), code=("train", "closedloop"))
    ev = with_storage(evaluate_task, state)
    out += collect([("evaluate", run_id, ev.submit(lake, run_dir, run_id, ekey))])
    return out


@flow(name="nav2goal-pipeline", validate_parameters=True)
def pipeline_flow(
    inbox: str,
    lake: str,
    state_dir: str | None = None,
    preset: str = "demo",
    config: dict[str, Any] | None = None,
    runner: str = "threads",
    runs_dir: str | None = None,
    until: str = "evaluate",
) -> FlowReport:
    """Ingest new inbox logs, smooth them, relabel, train and evaluate (cached by content).

    ``config`` holds per-stage overrides (``{"odometry": {...}, "train": {...}}``); ``runner``
    picks the per-log task runner (threads, dask, or a Dask scheduler address); ``until``
    names the last stage to run (ingest, odometry, relabel, train or evaluate).
    """
    if until not in UNTIL:
        raise ConfigError(f"until={until!r}: use one of {', '.join(UNTIL)}")
    cfg = PipelineConfig.model_validate({**(config or {}), "preset": preset})
    state = state_dir_for(lake, state_dir)
    logs = scan_inbox(inbox, cache=state / "inbox-hashes.json")
    lk = Lake(lake)
    known = set(lk.keys("logs"))
    report = FlowReport("pipeline", lk.root)
    report.notes.append(
        f"inbox {inbox}: {len(logs)} log(s), {sum(lg.log_id not in known for lg in logs)} new"
    )
    through: Through = "ingest" if until == "ingest" else "odometry"
    report.outcomes += run_log_stages(logs, lake, str(state), cfg, runner=runner, through=through)
    if UNTIL.index(until) >= UNTIL.index("relabel"):
        dataset = _dataset(lk, report.outcomes)
        runs = runs_dir or str(state / "runs")
        report.outcomes += downstream(lake, state, cfg, dataset, runs, until=until)
    publish_artifact(report)
    return report


def run_pipeline(
    inbox: str | Path,
    lake: str | Path,
    *,
    state_dir: str | Path | None = None,
    preset: str = "demo",
    config: dict[str, Any] | None = None,
    runner: str = "threads",
    runs_dir: str | Path | None = None,
    until: str = "evaluate",
) -> FlowReport:
    """Run :func:`pipeline_flow` once (ephemeral Prefect unless ``PREFECT_API_URL`` is set)."""
    return pipeline_flow(
        str(inbox),
        str(lake),
        str(state_dir) if state_dir else None,
        preset,
        config,
        runner,
        str(runs_dir) if runs_dir else None,
        until,
    )
