"""What every flow shares: state folder, result storage, task runners, outcomes, artifacts."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefect import Task
from prefect.futures import PrefectFuture
from prefect.task_runners import TaskRunner, ThreadPoolTaskRunner

from pipelines.flows.errors import ConfigError
from pipelines.flows.tasks import StageResult
from storage import Lake

__all__ = [
    "Outcome",
    "FlowReport",
    "state_dir_for",
    "with_storage",
    "make_task_runner",
    "collect",
    "publish_artifact",
]


@dataclass(frozen=True)
class Outcome:
    """The end state of one task: ``state`` is Prefect's state name (Completed, Cached, Failed)."""

    stage: str
    item: str
    state: str
    did_work: bool
    message: str = ""
    result: StageResult | None = None

    @property
    def ok(self) -> bool:
        return self.result is not None


@dataclass
class FlowReport:
    """What a flow run did, task by task (small and picklable: it is the flow's result)."""

    flow: str
    lake: str
    outcomes: list[Outcome] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.ok]

    @property
    def worked(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.did_work]

    def of(self, stage: str) -> list[Outcome]:
        return [o for o in self.outcomes if o.stage == stage]

    def to_markdown(self) -> str:
        """A markdown summary (the flow run's Prefect artifact)."""
        lines = [
            f"# {self.flow}",
            "",
            f"lake `{self.lake}`: {len(self.worked)} task(s) did work, "
            f"{sum(o.state == 'Cached' for o in self.outcomes)} cached, "
            f"{len(self.failed)} failed.",
            "",
            "| stage | item | state | work | detail |",
            "| --- | --- | --- | --- | --- |",
        ]
        for o in self.outcomes:
            detail = o.message or (o.result.status if o.result else "")
            detail = detail.replace("|", "/").replace("\n", " ")[:200]
            lines.append(
                f"| {o.stage} | `{o.item}` | {o.state} | {'yes' if o.did_work else 'no'} | {detail} |"
            )
        lines += [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"


def state_dir_for(lake: str, state_dir: str | None) -> Path:
    """The folder for Prefect results and caches: given, ``$NAV2GOAL_STATE``, or per lake
    under ``~/.cache/nav2goal/``."""
    if state_dir:
        return Path(state_dir).expanduser().resolve()
    if env := os.environ.get("NAV2GOAL_STATE"):
        return Path(env).expanduser().resolve()
    tag = hashlib.sha256(Lake(lake).root.encode()).hexdigest()[:16]
    return Path.home() / ".cache" / "nav2goal" / tag


def with_storage(t: Task[Any, Any], state: Path) -> Task[Any, Any]:
    """The task with its results and cache records persisted under ``state``."""
    return t.with_options(result_storage=state / "prefect-results")


def make_task_runner(runner: str) -> TaskRunner[Any]:
    """``threads`` (default), ``sequential``, ``dask`` (a local cluster) or a Dask scheduler
    address (``tcp://host:8786``)."""
    if runner in ("threads", ""):
        return ThreadPoolTaskRunner(max_workers=min(4, os.cpu_count() or 1))
    if runner == "sequential":
        return ThreadPoolTaskRunner(max_workers=1)
    if runner == "dask" or runner.startswith("dask:"):
        from prefect_dask.task_runners import DaskTaskRunner

        n = int(runner.split(":", 1)[1]) if ":" in runner else min(2, os.cpu_count() or 1)
        return DaskTaskRunner(
            cluster_kwargs={"n_workers": n, "threads_per_worker": 1, "dashboard_address": None}
        )
    if "://" in runner:
        from prefect_dask.task_runners import DaskTaskRunner

        return DaskTaskRunner(address=runner)
    raise ConfigError(
        f"task runner {runner!r}: use threads, sequential, dask, dask:<n> or a scheduler address"
    )


def collect(stage_items: Iterable[tuple[str, str, PrefectFuture[StageResult]]]) -> list[Outcome]:
    """Wait for futures and turn their states into outcomes (a failure never raises here)."""
    out: list[Outcome] = []
    for stage, item, fut in stage_items:
        fut.wait()
        st = fut.state
        if st.is_completed():
            res = fut.result()
            name = st.name or "Completed"
            out.append(Outcome(stage, item, name, res.did_work and name != "Cached", "", res))
        else:
            exc = fut.result(raise_on_failure=False)
            msg = str(exc) if isinstance(exc, BaseException) else (st.message or st.name or "")
            out.append(Outcome(stage, item, st.name or "Failed", False, msg.strip()))
    return out


def publish_artifact(report: FlowReport) -> None:
    """Publish the report as the flow run's markdown artifact (a no-op outside a flow run)."""
    from prefect.artifacts import create_markdown_artifact
    from prefect.context import FlowRunContext

    if FlowRunContext.get() is None:
        return
    create_markdown_artifact(
        markdown=report.to_markdown(),
        key=report.flow.replace("_", "-").lower(),
        description=f"{report.flow}: what this run did",
    )
