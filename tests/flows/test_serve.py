"""Acceptance: a real Prefect server on loopback, the end-to-end flow served on a short
interval, two logs dropped into the inbox, each ingested exactly once; a run killed midway
and run again leaves a consistent lake."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sample_logs import write_sensor_log

from pipelines.flows.ci_check import check_lake
from pipelines.flows.keys import file_sha256
from pipelines.flows.serving import server_command, server_env, wait_healthy
from storage import Lake

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """`prefect server start` on a free loopback port, SQLite under a temporary PREFECT_HOME."""
    port = _free_port()
    env = server_env(tmp_path_factory.mktemp("prefect-state"), port)
    env["PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS"] = "2"
    env["PREFECT_RUNNER_POLL_FREQUENCY"] = "1"
    env["PREFECT_LOGGING_LEVEL"] = "WARNING"
    proc = subprocess.Popen(server_command("127.0.0.1", port), env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        wait_healthy(env["PREFECT_API_URL"], timeout_s=120, proc=proc)
        yield env
    finally:
        _stop(proc)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipelines.cli", *args]


def _wait(pred: object, timeout_s: float, what: str, poll_s: float = 0.5) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():  # type: ignore[operator]
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _ingest_runs(api_url: str) -> dict[str, list[str]]:
    """Task-run name -> state names of every ingest task run the server knows."""
    import httpx

    r = httpx.post(f"{api_url}/task_runs/filter",
                   json={"task_runs": {"name": {"like_": "ingest-"}}, "limit": 200}, timeout=10)  # fmt: skip
    r.raise_for_status()
    out: dict[str, list[str]] = {}
    for tr in r.json():
        out.setdefault(tr["name"], []).append(tr["state"]["name"] if tr["state"] else "")
    return out


def test_served_flow_ingests_each_dropped_log_exactly_once(
    server: dict[str, str], tmp_path: Path
) -> None:
    inbox, lake, state = tmp_path / "inbox", tmp_path / "lake", tmp_path / "state"
    inbox.mkdir()
    serve = subprocess.Popen(
        _cli("serve", "--inbox", str(inbox), "--lake", str(lake), "--state", str(state),
             "--every", "2s", "--until", "ingest", "--name", "acceptance"),
        env=server, start_new_session=True, cwd=Path(__file__).parents[2],
    )  # fmt: skip
    try:
        a = write_sensor_log(inbox / "a.mcap", seed=21, seconds=2.0)
        ia = file_sha256(a)[:16]
        _wait(lambda: Lake(lake).keys("logs") == [ia], 120, "the first log in the lake")
        b = write_sensor_log(inbox / "b.mcap", seed=22, seconds=2.0)
        ib = file_sha256(b)[:16]
        _wait(lambda: sorted(Lake(lake).keys("logs")) == sorted([ia, ib]), 60, "the second log")
        # at least one more scheduled run after both logs are in: it must find nothing to do
        runs = _ingest_runs(server["PREFECT_API_URL"])
        n_b = len(runs.get(f"ingest-{ib}", []))
        _wait(lambda: len(_ingest_runs(server["PREFECT_API_URL"]).get(f"ingest-{ib}", [])) > n_b,
              60, "a later scheduled run")  # fmt: skip
    finally:
        _stop(serve)
    runs = _ingest_runs(server["PREFECT_API_URL"])
    for log_id in (ia, ib):
        states = runs[f"ingest-{log_id}"]
        # exactly one run did the work; every later one came from the cache
        assert states.count("Completed") == 1, (log_id, states)
        assert set(states) <= {"Completed", "Cached"} and "Cached" in states, (log_id, states)
    assert Lake(lake).read("logs").height == 2
    assert check_lake(str(lake), min_logs=2)[0] == []


def test_killed_run_then_rerun_leaves_a_consistent_lake(
    server: dict[str, str], tmp_path: Path
) -> None:
    inbox = tmp_path / "inbox"
    # Six logs, killed as soon as the first is in the lake (polled every 20 ms): the other five
    # cannot all land in that time, whatever the machine's speed.
    n_logs = 6
    for seed in range(31, 31 + n_logs):
        write_sensor_log(inbox / f"log{seed}.mcap", seed=seed, seconds=40.0)
    lake, state = tmp_path / "lake", tmp_path / "state"
    args = ("run", "--inbox", str(inbox), "--lake", str(lake), "--state", str(state),
            "--until", "ingest", "--runner", "sequential")  # fmt: skip
    proc = subprocess.Popen(_cli(*args), env=server, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    _wait(lambda: len(Lake(lake).keys("logs")) >= 1 or proc.poll() is not None, 120, "a log", 0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_at_kill = len(Lake(lake).keys("logs"))
    assert check_lake(str(lake), min_logs=1)[0] == []  # consistent even mid-run
    rerun = subprocess.run(_cli(*args), env=server, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert Lake(lake).read("logs").height == n_logs
    assert check_lake(str(lake), min_logs=n_logs)[0] == []
    # the same tables as one uninterrupted ingest (here without Prefect: the stage itself)
    from pipelines.ingest import ingest_log

    ref = tmp_path / "ref"
    for p in sorted(inbox.glob("*.mcap")):
        ingest_log(p, ref)
    for t in ("imu", "depth", "mag"):
        assert Lake(lake).content_hash(t) == Lake(ref).content_hash(t), t
    assert n_at_kill < n_logs, "the run finished before it was killed; make the logs longer"
