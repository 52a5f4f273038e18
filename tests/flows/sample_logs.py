"""Tiny real MCAP logs for the flow tests, written with the mcap_ros2 writer.

IMU at 100 Hz, pressure at 10 Hz and magnetometer at 20 Hz (no cameras): enough for ingest.
Each seed gives different bytes (so a different log id).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer
from rosbags.typesys import Stores, get_typestore

_TS = get_typestore(Stores.ROS2_HUMBLE)
_T0 = 1_700_000_000_000_000_000


def _msgdef(name: str) -> str:
    return str(_TS.generate_msgdef(name, ros_version=2)[0])


def _header(t_ns: int) -> dict[str, object]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
            "frame_id": "base_link"}  # fmt: skip


def write_sensor_log(path: Path, *, seed: int, seconds: float = 4.0) -> Path:
    """An MCAP log of ``seconds`` of IMU, pressure and magnetometer messages."""
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        w = Writer(f)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", _msgdef("sensor_msgs/msg/Imu"))
        prs = w.register_msgdef(
            "sensor_msgs/msg/FluidPressure", _msgdef("sensor_msgs/msg/FluidPressure")
        )
        mag = w.register_msgdef(
            "sensor_msgs/msg/MagneticField", _msgdef("sensor_msgs/msg/MagneticField")
        )
        n = int(seconds * 100)
        for i in range(n):
            t = _T0 + seed * 10_000_000_000 + i * 10_000_000
            g = rng.normal(0, 0.01, 3)
            a = rng.normal(0, 0.05, 3) + [0, 0, 9.80665]
            w.write_message(
                "/imu/data",
                imu,
                {
                    "header": _header(t),
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "orientation_covariance": [0.0] * 9,
                    "angular_velocity": dict(zip("xyz", map(float, g), strict=True)),
                    "angular_velocity_covariance": [0.0] * 9,
                    "linear_acceleration": dict(zip("xyz", map(float, a), strict=True)),
                    "linear_acceleration_covariance": [0.0] * 9,
                },
                log_time=t,
                publish_time=t,
            )
            if i % 10 == 0:
                depth = 5.0 + 0.01 * i / 100
                p = 101325.0 + 1025.0 * 9.80665 * depth + float(rng.normal(0, 20))
                w.write_message(
                    "/pressure",
                    prs,
                    {"header": _header(t), "fluid_pressure": p, "variance": 0.0},
                    log_time=t,
                    publish_time=t,
                )
            if i % 5 == 0:
                m = [float(v) for v in rng.normal(0, 1e-7, 3) + [0.0, 2.2e-5, -4.2e-5]]
                w.write_message(
                    "/mag",
                    mag,
                    {
                        "header": _header(t),
                        "magnetic_field": dict(zip("xyz", m, strict=True)),
                        "magnetic_field_covariance": [0.0] * 9,
                    },
                    log_time=t,
                    publish_time=t,
                )
        w.finish()
    tmp.replace(path)
    return path


def write_broken_log(path: Path) -> Path:
    """A file named like a log that is not one (ingest refuses it: not MCAP or a bag)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"this is not a robot log\n" * 16)
    return path


def task_states(report: object) -> dict[tuple[str, str], str]:
    """(stage, item) -> Prefect state name of a FlowReport's tasks."""
    return {(o.stage, o.item): o.state for o in report.outcomes}  # type: ignore[attr-defined]
