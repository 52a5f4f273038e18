"""Writers of real tiny test logs (mcap / mcap_ros2 / rosbags writers) with known contents."""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, IndexType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.typesys import Stores, get_typestore

T0 = 1_700_000_000_000_000_000
STORE = get_typestore(Stores.ROS2_HUMBLE)

ACTION_DEF = """std_msgs/Header header
int8 yaw_class
int8 pitch_class
string source
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def msgdef(typename: str) -> str:
    """ROS 2 .msg definition text with dependencies, as rosbag2 embeds it in MCAP schemas."""
    if typename == "nav2goal_msgs/msg/Action":
        return ACTION_DEF
    return STORE.generate_msgdef(typename, ros_version=2)[0]


def header(t_ns: int, frame: str = "base_link") -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


def jpeg(seed: int, w: int = 32, h: int = 24) -> bytes:
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return bytes(buf)


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _quat(w: float = 1.0) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sqrt(max(0.0, 1 - w * w)), "w": w}


@dataclass
class Msg:
    topic: str
    typename: str
    data: dict[str, Any]
    log_time: int
    encoding: str = "cdr"


@dataclass
class SampleLog:
    """What a sample log holds, to compare ingest's output with."""

    messages: list[Msg] = field(default_factory=list)

    def by_topic(self, topic: str) -> list[Msg]:
        return [m for m in self.messages if m.topic == topic]


def sample_messages(n_imu: int = 20, stamp_zero_every: int = 7) -> SampleLog:
    """The simulator's default topics plus /tf (not converted), time-ordered."""
    log = SampleLog()
    add = log.messages.append
    for i in range(n_imu):
        t = T0 + i * 10_000_000
        stamp = 0 if i % stamp_zero_every == 3 else t + 1000  # zero stamp: log time is used
        add(
            Msg(
                "/imu/data",
                "sensor_msgs/msg/Imu",
                {
                    "header": header(stamp),
                    "orientation": _quat(),
                    "orientation_covariance": [0.0] * 9,
                    "angular_velocity": _vec(0.01 * i, -0.02, 0.03),
                    "angular_velocity_covariance": [0.0] * 9,
                    "linear_acceleration": _vec(0.1, 0.2, 9.80665 + 0.001 * i),
                    "linear_acceleration_covariance": [0.0] * 9,
                },
                t,
            )
        )
        if i % 4 == 0:
            k = i // 4
            add(
                Msg(
                    "/pressure",
                    "sensor_msgs/msg/FluidPressure",
                    {
                        "header": header(t),
                        "fluid_pressure": 101325.0 + 1025 * 9.80665 * k,
                        "variance": 0.0,
                    },
                    t,
                )
            )
            rng = [1.5, 20.0, math.inf, 0.05, 3.0][k % 5]
            add(
                Msg(
                    "/sonar/range",
                    "sensor_msgs/msg/Range",
                    {
                        "header": header(t),
                        "radiation_type": 0,
                        "field_of_view": 0.5236,
                        "min_range": 0.1,
                        "max_range": 10.0,
                        "range": rng,
                    },
                    t,
                )
            )
            mz = math.nan if k == 2 else -4.2e-5
            add(
                Msg(
                    "/mag",
                    "sensor_msgs/msg/MagneticField",
                    {
                        "header": header(t),
                        "magnetic_field": _vec(0.0, 2.2e-5, mz),
                        "magnetic_field_covariance": [0.0] * 9,
                    },
                    t,
                )
            )
            pose = {"position": _vec(k * 1.0, 2.0, -3.0), "orientation": _quat(1.0)}
            add(
                Msg(
                    "/onboard/odom",
                    "nav_msgs/msg/Odometry",
                    {
                        "header": header(t),
                        "child_frame_id": "base_link",
                        "pose": {"pose": pose, "covariance": [0.0] * 36},
                        "twist": {
                            "twist": {"linear": _vec(0, 0, 0), "angular": _vec(0, 0, 0)},
                            "covariance": [0.0] * 36,
                        },
                    },
                    t,
                )
            )
            add(
                Msg(
                    "/ground_truth/pose",
                    "geometry_msgs/msg/PoseStamped",
                    {"header": header(t), "pose": pose},
                    t,
                )
            )
            add(
                Msg(
                    "/cmd/action",
                    "nav2goal_msgs/msg/Action",
                    {"header": header(t), "yaw_class": k - 2, "pitch_class": 1, "source": "expert"},
                    t,
                )
            )
            add(Msg("/tf", "tf2_msgs/msg/TFMessage", {"transforms": []}, t))
        if i % 5 == 0:
            for cam in ("front", "down"):
                add(
                    Msg(
                        f"/{cam}/image/compressed",
                        "sensor_msgs/msg/CompressedImage",
                        {
                            "header": header(t),
                            "format": "jpeg",
                            "data": jpeg(i + (100 if cam == "down" else 0)),
                        },
                        t,
                    )
                )
        if i % 10 == 0:
            for cam in ("front", "down"):
                fx = 100.0 + (i if cam == "front" else 0)  # front calibration changes once
                add(
                    Msg(
                        f"/{cam}/camera_info",
                        "sensor_msgs/msg/CameraInfo",
                        {
                            "header": header(t),
                            "height": 24,
                            "width": 32,
                            "distortion_model": "plumb_bob",
                            "d": [0.1, 0.0, 0.0, 0.0, 0.0],
                            "k": [fx, 0, 16, 0, fx, 12, 0, 0, 1],
                            "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                            "p": [fx, 0, 16, 0, 0, fx, 12, 0, 0, 0, 1, 0],
                            "binning_x": 0,
                            "binning_y": 0,
                            "roi": {
                                "x_offset": 0,
                                "y_offset": 0,
                                "height": 0,
                                "width": 0,
                                "do_rectify": False,
                            },
                        },
                        t,
                    )
                )
    return log


_ENCODERS: dict[str, Any] = {}


def encode_cdr(typename: str, data: dict[str, Any]) -> bytes:
    if typename not in _ENCODERS:
        _ENCODERS[typename] = serialize_dynamic(typename, msgdef(typename))[typename]
    return bytes(_ENCODERS[typename](data))


def write_mcap(
    path: Path,
    log: SampleLog,
    *,
    chunked: bool = True,
    compression: str = "zstd",
    chunk_size: int = 1024,
    index: bool = True,
    summary_extras: bool = True,
    metadata: dict[str, dict[str, str]] | None = None,
    attachment: bool = False,
) -> Path:
    """Write ``log`` with the mcap package's writer (ROS 2 CDR payloads, .msg schemas)."""
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    with open(path, "wb") as f:
        w = Writer(
            f,
            chunk_size=chunk_size,
            compression=comp[compression],
            index_types=IndexType.ALL if index else IndexType.NONE,
            repeat_channels=summary_extras,
            repeat_schemas=summary_extras,
            use_chunking=chunked,
            use_statistics=summary_extras,
            use_summary_offsets=summary_extras,
        )
        w.start(profile="ros2", library="nav2goal-tests")
        schemas: dict[str, int] = {}
        chans: dict[str, int] = {}
        for m in log.messages:
            if m.topic not in chans:
                if m.encoding == "json":
                    sid = w.register_schema(m.typename, "jsonschema", b"{}")
                    chans[m.topic] = w.register_channel(m.topic, "json", sid)
                else:
                    if m.typename not in schemas:
                        schemas[m.typename] = w.register_schema(
                            m.typename, "ros2msg", msgdef(m.typename).encode()
                        )
                    chans[m.topic] = w.register_channel(m.topic, "cdr", schemas[m.typename])
            payload = (
                json.dumps(m.data).encode()
                if m.encoding == "json"
                else encode_cdr(m.typename, m.data)
            )
            w.add_message(
                chans[m.topic], log_time=m.log_time, data=payload, publish_time=m.log_time
            )
        for name, rec in (metadata or {}).items():
            w.add_metadata(name, rec)
        if attachment:
            w.add_attachment(T0, T0, "notes.txt", "text/plain", b"x" * 100)
        w.finish()
    return path


def records(data: bytes) -> Iterator[tuple[int, int, int]]:
    """(opcode, start, end) of the top-level records of a valid MCAP file (test oracle)."""
    pos = 8
    while pos + 9 <= len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        yield op, pos, pos + 9 + length
        pos += 9 + length
