"""The per-log fan-out: one ingest task and one odometry task per log, on any task runner.

It is a sub-flow so the caller picks its task runner at run time (threads, or a Dask cluster
through prefect-dask): the tasks and their outputs are the same whichever runs them.
"""

from __future__ import annotations

from typing import Any, Literal

from prefect import flow

from pipelines.flows import keys
from pipelines.flows.config import PipelineConfig
from pipelines.flows.inbox import InboxLog
from pipelines.flows.runtime import Outcome, collect, make_task_runner, with_storage
from pipelines.flows.tasks import ingest_task, odometry_task
from pipelines.version import code_version
from storage import Lake

__all__ = ["Through", "log_stages_flow", "run_log_stages", "ingest_key"]

Through = Literal["ingest", "odometry"]


def ingest_key(sha256: str, config: Any, epoch: str) -> str:
    """Key of a log's ingest: its bytes' SHA-256, the ingest config and code, the lake epoch."""
    return keys.digest("ingest", sha256, keys.config_digest(config), code_version("ingest"), epoch)


@flow(name="nav2goal-log-stages", validate_parameters=False)
def log_stages_flow(
    logs: list[InboxLog],
    lake: str,
    state: str,
    config: PipelineConfig,
    through: Through = "odometry",
    odometry_logs: list[str] | None = None,
) -> list[Outcome]:
    """Ingest ``logs``, then smooth every log that ingested (and ``odometry_logs``)."""
    from pathlib import Path

    st = Path(state)
    lk = Lake(lake)
    epoch = keys.lake_epoch(lk)
    icfg = config.ingest_config()
    ing = with_storage(ingest_task, st)
    ikeys = {lg.log_id: ingest_key(lg.sha256, icfg, epoch) for lg in logs}
    outcomes = collect(
        ("ingest", lg.log_id, ing.submit(lg.path, lake, lg.log_id, ikeys[lg.log_id], icfg))
        for lg in logs
    )
    if through == "ingest":
        return outcomes
    todo = {o.item: ikeys[o.item] for o in outcomes if o.ok}
    for log_id in odometry_logs or []:
        todo.setdefault(log_id, keys.upstream_key(lk, "ingest", log_id, ("imu", "frames")))
    ocfg = config.odometry_config()
    odo = with_storage(odometry_task, st)
    outcomes += collect(
        (
            "odometry",
            log_id,
            odo.submit(lake, log_id, keys.stage_key("odometry", ikey, ocfg), ocfg),
        )
        for log_id, ikey in sorted(todo.items())
    )
    return outcomes


def run_log_stages(
    logs: list[InboxLog],
    lake: str,
    state: str,
    config: PipelineConfig,
    *,
    runner: str = "threads",
    through: Through = "odometry",
    odometry_logs: list[str] | None = None,
) -> list[Outcome]:
    """Run :func:`log_stages_flow` on the named task runner (see ``make_task_runner``)."""
    sub = log_stages_flow.with_options(task_runner=make_task_runner(runner))
    return sub(logs, lake, state, config, through, odometry_logs)
