"""Prefect tasks: thin, typed wrappers over the stage entry points (no stage logic here).

Every task takes lake paths, ids and a stage config, plus ``key``: the content key of its
result (:mod:`pipelines.flows.keys`), which is also its Prefect cache key. A task first asks
the lake's ledger whether the outputs for that key are already there (then it does no work),
else calls the stage, records the ledger entry and returns a small :class:`StageResult`.
Only transient I/O errors (``OSError`` other than a missing or forbidden path) are retried.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefect import Task, task
from prefect.cache_policies import CachePolicy
from prefect.client.schemas.objects import State, TaskRun
from prefect.context import TaskRunContext

from pipelines.flows import ledger, stages
from pipelines.flows.errors import StageFailedError
from storage import Lake

__all__ = [
    "StageResult",
    "CONTENT_KEY",
    "ingest_task",
    "odometry_task",
    "relabel_task",
    "train_task",
    "evaluate_task",
    "is_transient",
]

_PERMANENT_OS = (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)


@dataclass(frozen=True)
class StageResult:
    """What one stage did for one item (a log id, ``all`` logs, or a run id)."""

    stage: str
    item: str
    key: str
    did_work: bool
    status: str = "ok"
    summary: dict[str, Any] = field(default_factory=dict)


def _key_fn(ctx: TaskRunContext, params: dict[str, Any]) -> str | None:
    key = params.get("key")
    return f"nav2goal-{ctx.task.name}-{key}" if key else None


#: cache policy of every stage task: the ``key`` parameter (content, config, code version)
CONTENT_KEY: CachePolicy = CachePolicy.from_cache_key_fn(_key_fn)


def is_transient(exc: BaseException | None) -> bool:
    """True for I/O errors worth retrying (not a missing, forbidden or wrong-kind path)."""
    return isinstance(exc, OSError) and not isinstance(exc, _PERMANENT_OS)


def _retry_on_io(_task: Task[..., Any], _run: TaskRun, state: State[Any]) -> bool:
    return is_transient(state.data if isinstance(state.data, BaseException) else None)


_TASK_OPTS: dict[str, Any] = {
    "cache_policy": CONTENT_KEY,
    "persist_result": True,
    "retries": 2,
    "retry_delay_seconds": 1,
    "retry_condition_fn": _retry_on_io,
}


def _reuse(lake: Lake, stage: str, item: str, key: str) -> StageResult | None:
    entry = ledger.lookup(lake, stage, item)
    if entry is not None and entry.key == key:
        return StageResult(stage, item, key, False, "reused", entry.summary)
    return None


def _finish(
    lake: Lake, stage: str, item: str, key: str, summary: Any, outputs: list[tuple[str, str]]
) -> StageResult:
    d = stages.summary_dict(summary)
    ledger.record(lake, stage, item, key, d, outputs)
    did_work = not bool(d.get("skipped", False))
    return StageResult(stage, item, key, did_work, str(d.get("status", "ok")), d)


@task(name="ingest", task_run_name="ingest-{log_id}", **_TASK_OPTS)
def ingest_task(path: str, lake: str, log_id: str, key: str, config: Any) -> StageResult:
    """Ingest one log file into the lake (its partitions replace any earlier ones)."""
    lk = Lake(lake)
    if (done := _reuse(lk, "ingest", log_id, key)) is not None:
        return done
    # Re-ingest only when the ledger shows other settings (config or code) made the lake's
    # copy; without a ledger entry the lake's `logs` table decides (ingest skips known bytes).
    force = ledger.lookup(lk, "ingest", log_id) is not None
    if force:
        config = config.model_copy(update={"force": True})
    res = stages.entry("ingest")(path, lake, config=config)
    status = str(getattr(res, "status", "ok"))
    if status == "failed":
        warnings = "; ".join(str(w) for w in getattr(res, "warnings", []) or [])
        raise StageFailedError(f"log {path} ({log_id}): ingest failed: {warnings or 'no detail'}")
    return _finish(lk, "ingest", log_id, key, res, [("logs", log_id)])


@task(name="odometry", task_run_name="odometry-{log_id}", **_TASK_OPTS)
def odometry_task(lake: str, log_id: str, key: str, config: Any) -> StageResult:
    """Smooth one log's trajectory (writes its `vo` and `poses` partitions)."""
    lk = Lake(lake)
    if (done := _reuse(lk, "odometry", log_id, key)) is not None:
        return done
    res = stages.entry("odometry")(lake, log_id=log_id, config=config)
    return _finish(lk, "odometry", log_id, key, res, [("poses", log_id)])


@task(name="relabel", task_run_name="relabel-{n_logs}-logs", **_TASK_OPTS)
def relabel_task(lake: str, log_ids: list[str], n_logs: int, key: str, config: Any) -> StageResult:
    """Build samples, hindsight goals and the split over ``log_ids``."""
    lk = Lake(lake)
    if (done := _reuse(lk, "relabel", "all", key)) is not None:
        return done
    cfg = config.model_copy(update={"log_ids": tuple(sorted(log_ids))})
    res = stages.entry("relabel")(lake, config=cfg)
    done_logs = sorted(str(i) for i in getattr(res, "logs", log_ids))
    return _finish(lk, "relabel", "all", key, res, [("samples", i) for i in done_logs])


def _run_id(res: Any) -> str:
    for name in ("run_id", "id"):
        if (v := getattr(res, name, None)) is not None:
            return str(v)
    raise StageFailedError(f"train returned no run_id: {res!r}")


@task(name="train", task_run_name="train-{preset}", **_TASK_OPTS)
def train_task(lake: str, out_dir: str, preset: str, key: str, config: Any) -> StageResult:
    """Train a policy on the lake's relabelled data; the run lands under ``out_dir``."""
    lk = Lake(lake)
    if (done := _reuse(lk, "train", preset, key)) is not None:
        return done
    res = stages.entry("train")(lake, out_dir=out_dir, config=config)
    return _finish(lk, "train", preset, key, res, [("runs", _run_id(res))])


@task(name="evaluate", task_run_name="evaluate-{run_id}", **_TASK_OPTS)
def evaluate_task(lake: str, run_dir: str, run_id: str, key: str) -> StageResult:
    """Evaluate a trained run (offline metrics and closed-loop results)."""
    lk = Lake(lake)
    if (done := _reuse(lk, "evaluate", run_id, key)) is not None:
        return done
    res = stages.entry("evaluate")(Path(run_dir))
    return _finish(lk, "evaluate", run_id, key, res, [])
