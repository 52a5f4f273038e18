"""The ingest flow on real MCAP logs: per-log tasks, content caching, bad logs, artifacts."""

from __future__ import annotations

from pathlib import Path

import pytest
from sample_logs import task_states, write_broken_log, write_sensor_log

from pipelines.flows import ingest_flow
from pipelines.flows.keys import file_sha256
from storage import Lake

pytestmark = pytest.mark.usefixtures("prefect_harness")


def test_ingest_flow_caches_by_content_and_isolates_a_bad_log(tmp_path: Path) -> None:
    inbox, lake, state = tmp_path / "inbox", str(tmp_path / "lake"), str(tmp_path / "state")
    a = write_sensor_log(inbox / "a.mcap", seed=1)
    b = write_sensor_log(inbox / "b.mcap", seed=2)
    bad = write_broken_log(inbox / "bad.mcap")
    ia, ib, ibad = (file_sha256(p)[:16] for p in (a, b, bad))

    first = ingest_flow(str(inbox), lake, state)
    s1 = task_states(first)
    assert s1[("ingest", ia)] == s1[("ingest", ib)] == "Completed"
    assert s1[("ingest", ibad)] == "Failed"
    (failed,) = first.failed
    assert str(bad) in failed.message and "not a robot log" in failed.message
    assert sorted(Lake(lake).keys("logs")) == sorted([ia, ib])
    assert {o.item for o in first.worked} == {ia, ib}
    hashes = {t: Lake(lake).content_hash(t) for t in ("imu", "depth", "mag")}

    # nothing new: every good log is Cached, no work; the bad one fails again on its own
    second = ingest_flow(str(inbox), lake, state)
    s2 = task_states(second)
    assert s2[("ingest", ia)] == s2[("ingest", ib)] == "Cached"
    assert s2[("ingest", ibad)] == "Failed" and not second.worked
    assert {t: Lake(lake).content_hash(t) for t in hashes} == hashes

    # a fresh state folder (no Prefect cache): the lake's ledger still says "done"
    third = ingest_flow(str(inbox), lake, str(tmp_path / "state2"))
    assert task_states(third)[("ingest", ia)] == "Completed" and not third.worked

    # a changed ingest config recomputes every log's ingest, and only that
    fourth = ingest_flow(str(inbox), lake, state, {"ingest": {"stamp_offset_warn_s": 30.0}})
    assert task_states(fourth)[("ingest", ia)] == "Completed"
    assert {o.item for o in fourth.worked} == {ia, ib}
    assert Lake(lake).read("logs").height == 2
    assert {t: Lake(lake).content_hash(t) for t in hashes} == hashes


def test_flow_run_publishes_a_markdown_artifact(tmp_path: Path) -> None:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey

    inbox = tmp_path / "inbox"
    a = write_sensor_log(inbox / "a.mcap", seed=3, seconds=1.0)
    ingest_flow(str(inbox), str(tmp_path / "lake"), str(tmp_path / "state"))
    with get_client(sync_client=True) as client:
        arts = client.read_artifacts(
            artifact_filter=ArtifactFilter(key=ArtifactFilterKey(any_=["ingest"]))
        )
    assert arts, "no 'ingest' artifact"
    md = str(arts[-1].data)
    assert md.startswith("# ingest") and file_sha256(a)[:16] in "".join(str(x.data) for x in arts)
