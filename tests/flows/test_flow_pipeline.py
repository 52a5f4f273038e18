"""The end-to-end flow on simulated logs: every stage, then nothing to do, then a changed
config recomputes exactly what depends on it; the Dask runner writes identical tables."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from sample_logs import task_states

from pipelines.flows import FlowReport, run_pipeline
from pipelines.flows.ci_check import check_lake
from pipelines.flows.keys import file_sha256
from storage import Lake

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]

#: the smallest training that still runs every step (tiny preset, one epoch)
FAST = {"train": {"optim": {"epochs": 1}}, "relabel": {"tau": 12}}
DATA_TABLES = ("imu", "depth", "sonar", "mag", "frames", "cameras", "actions", "vo", "poses")


def _ids(inbox: Path) -> list[str]:
    return sorted(file_sha256(p)[:16] for p in inbox.glob("*.mcap"))


@dataclass(frozen=True)
class FirstRun:
    lake: Path
    state: Path
    report: FlowReport
    hashes: dict[str, str]


@pytest.fixture(scope="module")
def first_run(sim_inbox: Path, tmp_path_factory: pytest.TempPathFactory) -> FirstRun:
    """The end-to-end flow once over the simulated inbox (default runner)."""
    root = tmp_path_factory.mktemp("e2e")
    lake, state = root / "lake", root / "state"
    rep = run_pipeline(sim_inbox, lake, state_dir=state, preset="tiny", config=FAST)
    hashes = {t: Lake(lake).content_hash(t) for t in (*DATA_TABLES, "samples", "goals")}
    return FirstRun(lake, state, rep, hashes)


def test_end_to_end_then_cached_then_config_change(sim_inbox: Path, first_run: FirstRun) -> None:
    lake, state, first = first_run.lake, first_run.state, first_run.report
    ids = _ids(sim_inbox)
    assert not first.failed, first.to_markdown()
    s1 = task_states(first)
    stages = [o.stage for o in first.outcomes]
    assert stages == ["ingest"] * 2 + ["odometry"] * 2 + ["relabel", "train", "evaluate"]
    assert set(s1.values()) == {"Completed"} and len(first.worked) == 7
    problems, _ = check_lake(str(lake), min_logs=2)
    assert problems == []
    assert Lake(lake).keys("poses") == ids and Lake(lake).keys("samples") == ids
    assert Lake(lake).read("runs")["kind"].sort().to_list() == ["evaluate", "train-bc"]

    # nothing new: no stage work, every task Cached, the tables untouched
    second = run_pipeline(sim_inbox, lake, state_dir=state, preset="tiny", config=FAST)
    assert set(task_states(second).values()) == {"Cached"} and not second.worked
    assert {t: Lake(lake).content_hash(t) for t in first_run.hashes} == first_run.hashes

    # a changed odometry config: ingest stays cached, odometry and what follows recompute
    cfg = {**FAST, "odometry": {"rate_hz": 5.0}}
    third = run_pipeline(sim_inbox, lake, state_dir=state, preset="tiny", config=cfg,
                         until="relabel")  # fmt: skip
    s3 = task_states(third)
    assert [s3[("ingest", i)] for i in ids] == ["Cached", "Cached"]
    assert {o.stage for o in third.worked} == {"odometry", "relabel"}
    assert len(third.worked) == 3
    assert Lake(lake).content_hash("imu") == first_run.hashes["imu"]
    assert Lake(lake).content_hash("poses") != first_run.hashes["poses"]


def test_dask_runner_writes_identical_tables(
    sim_inbox: Path, first_run: FirstRun, tmp_path: Path
) -> None:
    rep = run_pipeline(sim_inbox, tmp_path / "lake", state_dir=tmp_path / "state",
                       preset="tiny", config=FAST, runner="dask:2", until="odometry")  # fmt: skip
    assert not rep.failed, rep.to_markdown()
    assert len(rep.worked) == 4
    dask_lake = Lake(tmp_path / "lake")
    for t in DATA_TABLES:
        assert dask_lake.content_hash(t) == first_run.hashes[t], t
