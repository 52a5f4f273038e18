"""ROS 1 bags and ROS 2 bag folders written with rosbags' writers; the real third-party logs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from logs import T0, jpeg
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from pipelines.ingest import IngestError, ingest_log
from storage import Lake

REAL = Path("/work/shared/data/real")
if not REAL.is_dir():
    REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


def _msgs(store):  # noqa: ANN001, ANN202
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    V3 = store.types["geometry_msgs/msg/Vector3"]
    Q = store.types["geometry_msgs/msg/Quaternion"]
    Imu = store.types["sensor_msgs/msg/Imu"]
    CI = store.types["sensor_msgs/msg/CompressedImage"]
    out = []
    for i in range(10):
        t = T0 + i * 10**7
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        h = (
            Header(seq=i, stamp=stamp, frame_id="imu")
            if _has_seq(store)
            else Header(stamp=stamp, frame_id="imu")
        )
        z9 = np.zeros(9)
        out.append(
            (
                "/imu/data",
                "sensor_msgs/msg/Imu",
                t,
                Imu(
                    header=h,
                    orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=z9,
                    angular_velocity=V3(x=0.1 * i, y=0.0, z=0.0),
                    angular_velocity_covariance=z9,
                    linear_acceleration=V3(x=0.0, y=0.0, z=9.8),
                    linear_acceleration_covariance=z9,
                ),
            )
        )
        if i % 3 == 0:
            data = np.frombuffer(jpeg(i), np.uint8)
            out.append(
                (
                    "/front/image/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t,
                    CI(header=h, format="jpeg", data=data),
                )
            )
    return out


def _has_seq(store) -> bool:  # noqa: ANN001
    return any(f[0] == "seq" for f in store.fielddefs["std_msgs/msg/Header"][1])


def _check(r, tmp_path: Path) -> None:  # noqa: ANN001
    assert r.status == "ok" and r.n_messages == 14
    assert r.rows == {"imu": 10, "frames": 4}
    lake = Lake(tmp_path / "lake")
    imu = lake.read("imu", r.log_id)
    np.testing.assert_allclose(imu["gx"], [0.1 * i for i in range(10)])
    assert imu["t_ns"][0] == T0
    fr = lake.read("frames", r.log_id)
    assert fr["image"][1] == jpeg(3) and set(fr["camera"]) == {"front"}


def test_ros1_bag(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    p = tmp_path / "log.bag"
    with Writer1(p) as w:
        conns = {}
        for topic, typ, t, msg in _msgs(store):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t, store.serialize_ros1(msg, typ))
    _check(ingest_log(p, tmp_path / "lake"), tmp_path)


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bag_folder(plugin: StoragePlugin, tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    p = tmp_path / "bag"
    with Writer2(p, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, msg in _msgs(store):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t, store.serialize_cdr(msg, typ))
    p.chmod(0o555)  # read-only: ingest must not create sidecars there
    try:
        r = ingest_log(p, tmp_path / "lake")
        _check(r, tmp_path)
        assert not [f for f in p.iterdir() if f.name.endswith(("-wal", "-shm"))]
        again = ingest_log(p, tmp_path / "lake")
        assert again.skipped and again.log_id == r.log_id
    finally:
        p.chmod(0o755)
    copy = tmp_path / "copy"
    shutil.copytree(p, copy)
    assert ingest_log(copy, tmp_path / "lake").log_id == r.log_id  # identity is the bytes


def _real_logs() -> list[Path]:
    if not REAL.is_dir():
        return []
    out = []
    for p in sorted(REAL.rglob("*")):
        if (
            p.is_dir()
            and (p / "metadata.yaml").is_file()
            or p.is_file()
            and p.suffix in (".bag", ".mcap", ".db3", ".txt")
            or p.is_dir()
            and p.name == "multiple_files"
        ):
            out.append(p)
    return out


# what each real log is known to hold (README of the data folder)
KNOWN = {
    "imu_filter_madgwick/sample/phidgets_imu_upside_down.bag": (27928, {"imu": 13964, "mag": 6974}),
    "imu_filter_madgwick/sample/ardrone_imu.bag": (8616, {"imu": 4308, "mag": 4308}),
    "robot_pose_ekf/test/gps_data.bag": (12303, {"imu": 316}),
    "rosbag2_py/test/resources/mcap/convert_a": (150, {}),
    "rosbag2_py/test/resources/sqlite3/talker": (20, {}),
    "rerun/rosbag2_2025_09_10-13_03_56_0.mcap": (
        194,
        {"imu": 1, "depth": 10, "sonar": 10, "mag": 1, "cameras": 1, "frames": 2},
    ),
    "aruco_detect/test/aruco_marker.bag": (2, {"cameras": 1, "frames": 1}),
    "ros_numpy/test/test.bag": (9, {"frames": 2}),
}


@pytest.mark.skipif(not REAL.is_dir(), reason="shared real data not present")
@pytest.mark.parametrize("path", _real_logs(), ids=lambda p: str(p.relative_to(REAL)))
def test_real_logs_ingest_or_fail_clearly(
    path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    lake = tmp_path_factory.mktemp("real")
    rel = str(path.relative_to(REAL))
    if path.suffix == ".txt" or path.name == "empty-file.bag":
        with pytest.raises(IngestError, match="not a robot log|empty file"):
            ingest_log(path, lake)
        return
    r = ingest_log(path, lake)
    assert r.status == "ok", r.warnings
    for key, (n, rows) in KNOWN.items():
        if rel.endswith(key):
            assert (r.n_messages, r.rows) == (n, rows)
    if r.rows:
        row = Lake(lake).read("logs", r.log_id).row(0, named=True)
        assert row["n_messages"] == r.n_messages and sorted(r.rows) == row["tables"]
    if rel.endswith("gps_data.bag"):  # IMU in g: scaled to m/s^2
        az = Lake(lake).read("imu", r.log_id)["az"].abs().median()
        assert 9.0 < az < 11.0
        assert any("/encoder" in w and "/gps" in w for w in r.warnings)
