"""Pure parts of the flows: keys, intervals, inbox scanning, retry policy, configs."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from prefect.states import Completed, Failed
from sample_logs import write_sensor_log

from pipelines.flows import keys
from pipelines.flows.config import PipelineConfig, load_pipeline_config
from pipelines.flows.errors import ConfigError, InboxError
from pipelines.flows.inbox import scan_inbox
from pipelines.flows.runtime import FlowReport, Outcome, make_task_runner
from pipelines.flows.serving import parse_interval
from pipelines.flows.tasks import StageResult, _retry_on_io, ingest_task, is_transient


def test_stage_key_depends_on_upstream_config_and_code() -> None:
    base = keys.stage_key("odometry", "up", {"rate_hz": 10.0})
    assert base == keys.stage_key("odometry", "up", {"rate_hz": 10.0})
    assert base != keys.stage_key("odometry", "up2", {"rate_hz": 10.0})
    assert base != keys.stage_key("odometry", "up", {"rate_hz": 5.0})
    assert base != keys.stage_key("odometry", "up", {"rate_hz": 10.0}, code=("odometry", "sim"))
    # a pydantic config hashes like its JSON
    cfg = PipelineConfig(preset="tiny")
    assert keys.config_digest(cfg) == keys.config_digest(cfg.model_dump(mode="json"))


@given(st.dictionaries(st.text(min_size=1, max_size=5), st.integers(), max_size=6))
def test_config_digest_ignores_key_order(d: dict[str, int]) -> None:
    assert keys.config_digest(d) == keys.config_digest(dict(reversed(list(d.items()))))


@pytest.mark.parametrize(
    ("text", "seconds"), [("90", 90), ("30s", 30), ("15m", 900), ("2h", 7200), ("1d", 86400)]
)
def test_parse_interval(text: str, seconds: int) -> None:
    assert parse_interval(text) == timedelta(seconds=seconds)


@pytest.mark.parametrize("text", ["", "fast", "15 minutes", "0s", "-5m"])
def test_parse_interval_rejects(text: str) -> None:
    with pytest.raises(ConfigError, match="--every"):
        parse_interval(text)


def test_scan_inbox_ids_skips_partial_and_caches(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    a = write_sensor_log(inbox / "a.mcap", seed=1, seconds=0.5)
    (inbox / "b.mcap.part").write_bytes(b"half a log")
    (inbox / ".c.mcap").write_bytes(b"hidden")
    (inbox / "notes.txt").write_text("not a log")
    cache = tmp_path / "state" / "hashes.json"
    logs = scan_inbox(inbox, cache=cache)
    assert [Path(lg.path).name for lg in logs] == ["a.mcap"]
    sha = keys.file_sha256(a)
    assert logs[0].sha256 == sha and logs[0].log_id == sha[:16]
    assert cache.exists() and scan_inbox(inbox, cache=cache) == logs
    with pytest.raises(InboxError, match="no such folder"):
        scan_inbox(tmp_path / "missing")


def test_only_transient_io_errors_retry() -> None:
    assert is_transient(OSError(5, "I/O error"))
    assert is_transient(TimeoutError("slow disk"))
    for e in (FileNotFoundError("gone"), PermissionError("no"), ValueError("bad"), None):
        assert not is_transient(e)
    assert _retry_on_io(ingest_task, None, Failed(data=ConnectionResetError("peer")))  # type: ignore[arg-type]
    assert not _retry_on_io(ingest_task, None, Failed(data=KeyError("x")))  # type: ignore[arg-type]


def test_pipeline_config_errors_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="preset"):
        load_pipeline_config(preset="huge")
    p = tmp_path / "c.toml"
    p.write_text('preset = "tiny"\n[odometry]\nrate_hz = -1\n')
    cfg = load_pipeline_config(p)
    with pytest.raises(ConfigError, match=r"\[odometry\]: field 'rate_hz'"):
        cfg.odometry_config()
    p.write_text("[relabel]\ntau = 0\n")
    with pytest.raises(ConfigError, match=r"\[relabel\]: field 'tau'"):
        load_pipeline_config(p).relabel_config()
    assert load_pipeline_config(None, preset="tiny").train_config().preset == "tiny"


def test_task_runner_names() -> None:
    from prefect.task_runners import ThreadPoolTaskRunner

    seq = make_task_runner("sequential")
    assert isinstance(seq, ThreadPoolTaskRunner) and seq._max_workers == 1
    with pytest.raises(ConfigError, match="task runner 'spark'"):
        make_task_runner("spark")


def test_report_markdown_counts_states() -> None:
    r = StageResult("ingest", "abc", "k", True)
    rep = FlowReport(
        "pipeline",
        "/lake",
        [
            Outcome("ingest", "abc", "Completed", True, "", r),
            Outcome("ingest", "def", "Cached", False, "", r),
            Outcome("ingest", "bad", "Failed", False, "log x: not a robot log"),
        ],
    )
    md = rep.to_markdown()
    assert "1 task(s) did work, 1 cached, 1 failed" in md
    assert "| ingest | `bad` | Failed | no | log x: not a robot log |" in md
    assert Completed().name == "Completed"


def test_scan_inbox_takes_rosbag2_folders_with_ingests_id(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    from pipelines.ingest import ingest_log

    store = get_typestore(Stores.ROS2_HUMBLE)
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    bag = inbox / "dive1"
    imu_t = "sensor_msgs/msg/Imu"
    Imu = store.types[imu_t]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    Quat, Vec = (
        store.types["geometry_msgs/msg/Quaternion"],
        store.types["geometry_msgs/msg/Vector3"],
    )
    with Writer2(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/imu", imu_t, typestore=store)
        for i in range(5):
            t = 1_000_000_000 + i * 10_000_000
            cov = np.zeros(9)
            msg = Imu(Header(Time(t // 10**9, t % 10**9), "base_link"), Quat(0, 0, 0, 1), cov,
                      Vec(0, 0, 0), cov, Vec(0, 0, 9.8), cov)  # fmt: skip
            w.write(conn, t, store.serialize_cdr(msg, imu_t))
    (inbox / "dive2.part").mkdir()  # a folder still being copied
    (inbox / "dive2.part" / "metadata.yaml").write_text("half")
    (inbox / "photos").mkdir()  # not a bag
    logs = scan_inbox(inbox, cache=tmp_path / "state" / "hashes.json")
    assert [Path(lg.path).name for lg in logs] == ["dive1"]
    r = ingest_log(bag, tmp_path / "lake")
    assert logs[0].log_id == r.log_id and logs[0].bytes == sum(
        f.stat().st_size for f in bag.iterdir()
    )
