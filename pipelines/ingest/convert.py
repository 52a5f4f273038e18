"""Converters from decoded messages to contract table rows, one registry entry per type.

Times are int64 ns: the header stamp, or the log time where the stamp is zero (contract).
Units: IMU rad/s and m/s^2 (body FLU, gravity included), pressure Pa, depth m (positive
down), range m, magnetic field T, poses m and unit quaternions (w, x, y, z).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipelines.ingest.config import IngestConfig
from pipelines.ingest.images import compressed_info, encode_raw
from pipelines.ingest.sink import Sink

__all__ = [
    "Converter",
    "TABLE_TYPES",
    "AUTO_TABLE",
    "make_converter",
    "stamp_ns",
    "camera_from_topic",
]

_POSE_TYPES = frozenset(
    {
        "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
    }
)
#: message types each table can be converted from
TABLE_TYPES: dict[str, frozenset[str]] = {
    "imu": frozenset({"sensor_msgs/msg/Imu"}),
    "depth": frozenset({"sensor_msgs/msg/FluidPressure"}),
    "sonar": frozenset({"sensor_msgs/msg/Range"}),
    "mag": frozenset({"sensor_msgs/msg/MagneticField"}),
    "frames": frozenset(
        {"sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image", "foxglove.CompressedImage"}
    ),
    "cameras": frozenset({"sensor_msgs/msg/CameraInfo", "foxglove.CameraCalibration"}),
    "onboard_odom": _POSE_TYPES,
    "ground_truth": _POSE_TYPES,
    "actions": frozenset({"nav2goal_msgs/msg/Action"}),
}
#: the table a type goes to when no map names its topic (PoseStamped only by map or default)
AUTO_TABLE: dict[str, str] = {
    "sensor_msgs/msg/Imu": "imu",
    "sensor_msgs/msg/FluidPressure": "depth",
    "sensor_msgs/msg/Range": "sonar",
    "sensor_msgs/msg/MagneticField": "mag",
    "sensor_msgs/msg/CompressedImage": "frames",
    "sensor_msgs/msg/Image": "frames",
    "foxglove.CompressedImage": "frames",
    "sensor_msgs/msg/CameraInfo": "cameras",
    "foxglove.CameraCalibration": "cameras",
    "nav_msgs/msg/Odometry": "onboard_odom",
    "nav2goal_msgs/msg/Action": "actions",
}
_ACTION_SOURCES = frozenset({"expert", "policy", "label", "exploration"})


def camera_from_topic(topic: str) -> str:
    """'/front/image/compressed' -> 'front'; a one-segment topic is its own name."""
    parts = [p for p in topic.split("/") if p]
    return parts[0] if parts else "camera"


def stamp_ns(msg: Any, log_time_ns: int) -> int:
    """Header stamp in ns, or the log time when the message has no (or a zero) stamp."""
    h = getattr(msg, "header", None)
    s = getattr(h, "stamp", None) if h is not None else getattr(msg, "timestamp", None)
    if s is None:
        return log_time_ns
    ns: Any = getattr(s, "nanosec", None)
    if ns is None:
        ns = getattr(s, "nsec", 0)
    t = int(s.sec) * 1_000_000_000 + int(ns)
    return t if t != 0 else log_time_ns


def _field(msg: Any, *names: str) -> Any:
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise AttributeError(f"message has none of the fields {names}")


@dataclass
class _Ctx:
    topic: str
    msgtype: str
    config: IngestConfig
    sink: Sink
    camera: str | None = None
    accel_units: str = "auto"


class Converter:
    """Feeds decoded messages of one topic into the sink; counts what it drops."""

    table = ""

    def __init__(self, ctx: _Ctx) -> None:
        self.ctx = ctx
        self.sink = ctx.sink
        self.n_in = 0
        self.n_dropped = 0
        self.n_failed = 0
        self.first_error = ""
        self.notes: list[str] = []
        self._offset_checked = False

    def t(self, msg: Any, log_t: int) -> int:
        t = stamp_ns(msg, log_t)
        if not self._offset_checked:
            self._offset_checked = True
            off = abs(t - log_t) / 1e9
            if off > self.ctx.config.stamp_offset_warn_s:
                self.notes.append(
                    f"topic {self.ctx.topic!r}: header stamps are {off:.0f} s from the log "
                    "time; t_ns keeps the header stamp (contract)"
                )
        return t

    def feed(self, msg: Any, log_t: int) -> None:
        raise NotImplementedError

    def failed(self, e: BaseException) -> None:
        self.n_failed += 1
        if not self.first_error:
            self.first_error = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"

    def finish(self) -> list[str]:
        """Emit what is pending; returns warnings about this topic."""
        out = list(self.notes)
        if self.n_failed:
            out.append(
                f"topic {self.ctx.topic!r}: {self.n_failed} message(s) could not be decoded or "
                f"converted and were skipped (first: {self.first_error})"
            )
        return out


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


class ImuConverter(Converter):
    table = "imu"
    _PROBE = 64

    def __init__(self, ctx: _Ctx) -> None:
        super().__init__(ctx)
        units = ctx.accel_units if ctx.accel_units != "auto" else ctx.config.imu_accel_units
        self._scale: float | None = (
            None if units == "auto" else (ctx.config.gravity_m_s2 if units == "g" else 1.0)
        )
        self._pending: list[tuple[Any, ...]] = []

    def feed(self, msg: Any, log_t: int) -> None:
        w, a = msg.angular_velocity, msg.linear_acceleration
        row = (self.t(msg, log_t), w.x, w.y, w.z, a.x, a.y, a.z)
        if not _finite(*row[1:]):
            self.n_dropped += 1
            return
        if self._scale is None:
            self._pending.append(row)
            if len(self._pending) >= self._PROBE:
                self._decide()
            return
        s = self._scale
        if s != 1.0:
            row = (*row[:4], row[4] * s, row[5] * s, row[6] * s)
        self.sink.add("imu", row)

    def _decide(self) -> None:
        norms = [math.sqrt(r[4] ** 2 + r[5] ** 2 + r[6] ** 2) for r in self._pending]
        med = float(np.median(norms)) if norms else 9.8
        g = self.ctx.config.gravity_m_s2
        if 0.5 < med < 2.0:
            self._scale = g
            self.notes.append(
                f"topic {self.ctx.topic!r}: median |acceleration| {med:.2f} looks like g, not "
                f"m/s^2; scaled by {g} (set accel_units in the topic map to override)"
            )
        else:
            self._scale = 1.0
        pending, self._pending = self._pending, []
        for r in pending:
            self.sink.add("imu", r if self._scale == 1.0 else (*r[:4], *(x * g for x in r[4:])))

    def finish(self) -> list[str]:
        if self._scale is None:
            self._decide()
        if self.n_dropped:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.n_dropped} IMU sample(s) with non-finite "
                "values dropped"
            )
        return super().finish()


class DepthConverter(Converter):
    table = "depth"

    def feed(self, msg: Any, log_t: int) -> None:
        p = float(msg.fluid_pressure)
        if not math.isfinite(p):
            self.n_dropped += 1
            return
        c = self.ctx.config
        depth = (p - c.surface_pressure_pa) / (c.water_density_kg_m3 * c.gravity_m_s2)
        self.sink.add("depth", (self.t(msg, log_t), p, depth))

    def finish(self) -> list[str]:
        if self.n_dropped:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.n_dropped} non-finite pressures dropped"
            )
        return super().finish()


class SonarConverter(Converter):
    table = "sonar"

    def feed(self, msg: Any, log_t: int) -> None:
        r, lo, hi = float(msg.range), float(msg.min_range), float(msg.max_range)
        valid = math.isfinite(r) and lo <= r <= hi
        fov = float(msg.field_of_view)
        self.sink.add("sonar", (self.t(msg, log_t), r, valid, lo, hi, fov))


class MagConverter(Converter):
    table = "mag"

    def feed(self, msg: Any, log_t: int) -> None:
        self.n_in += 1
        m = msg.magnetic_field
        x, y, z = float(m.x), float(m.y), float(m.z)
        if not _finite(x, y, z):
            self.n_dropped += 1
            return
        self.sink.add("mag", (self.t(msg, log_t), x, y, z))

    def finish(self) -> list[str]:
        if self.n_dropped:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.n_dropped} of {self.n_in} "
                "magnetometer sample(s) non-finite (NaN) and dropped"
            )
        return super().finish()


def _bytes_of(data: Any) -> bytes:
    if isinstance(data, bytes):
        return data
    if isinstance(data, str):  # JSON (foxglove) images are base64
        return base64.b64decode(data, validate=False)
    if isinstance(data, np.ndarray):
        return data.tobytes()
    return bytes(data)


class FrameConverter(Converter):
    table = "frames"

    def __init__(self, ctx: _Ctx) -> None:
        super().__init__(ctx)
        self.camera = ctx.camera or camera_from_topic(ctx.topic)
        self.idx = 0
        self.unsupported = 0
        self.raw = ctx.msgtype == "sensor_msgs/msg/Image"

    def feed(self, msg: Any, log_t: int) -> None:
        t = self.t(msg, log_t)
        if self.raw:
            c = self.ctx.config
            try:
                img = encode_raw(
                    msg.data,
                    int(msg.width),
                    int(msg.height),
                    int(msg.step),
                    str(msg.encoding),
                    bool(msg.is_bigendian),
                    c.raw_image_encoding,
                    c.jpeg_quality,
                )
            except ValueError as e:
                self.unsupported += 1
                self.first_error = self.first_error or str(e)
                return
            enc: str = c.raw_image_encoding
            w, h = int(msg.width), int(msg.height)
        else:
            img = _bytes_of(msg.data)
            info = compressed_info(img)
            if info is None:
                self.unsupported += 1
                if not self.first_error:
                    self.first_error = f"format {getattr(msg, 'format', '?')!r}"
                return
            enc, w, h = info
        self.sink.add_image((self.camera, t, self.idx, w, h, enc, img), len(img))
        self.idx += 1

    def finish(self) -> list[str]:
        if self.unsupported:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.unsupported} image(s) neither JPEG/PNG nor a "
                f"supported raw encoding, skipped ({self.first_error})"
            )
        return super().finish()


class CameraInfoConverter(Converter):
    table = "cameras"

    def __init__(self, ctx: _Ctx) -> None:
        super().__init__(ctx)
        self.camera = ctx.camera or camera_from_topic(ctx.topic)
        self.last: tuple[Any, ...] | None = None

    def feed(self, msg: Any, log_t: int) -> None:
        k = [float(v) for v in _field(msg, "k", "K")]
        d = [float(v) for v in _field(msg, "d", "D")]
        if len(k) != 9:
            raise ValueError(f"camera matrix has {len(k)} values, not 9")
        model = str(msg.distortion_model)
        w, h = int(msg.width), int(msg.height)
        key = (w, h, tuple(k), tuple(d), model)
        if key == self.last:
            return
        self.last = key
        row = (self.camera, self.t(msg, log_t), w, h, k[0], k[4], k[2], k[5], model, d)
        self.sink.add("cameras", row)


class PoseConverter(Converter):
    def __init__(self, ctx: _Ctx, table: str) -> None:
        super().__init__(ctx)
        self.table = table

    def feed(self, msg: Any, log_t: int) -> None:
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        p, q = pose.position, pose.orientation
        row = (self.t(msg, log_t), p.x, p.y, p.z, q.w, q.x, q.y, q.z)
        self.sink.add(self.table, row)


class ActionConverter(Converter):
    table = "actions"

    def feed(self, msg: Any, log_t: int) -> None:
        y, p, src = int(msg.yaw_class), int(msg.pitch_class), str(msg.source)
        if not (-3 <= y <= 3 and -3 <= p <= 3):
            raise ValueError(f"action classes ({y}, {p}) outside -3..3")
        if src not in _ACTION_SOURCES:
            self.notes.append(f"topic {self.ctx.topic!r}: unknown action source {src!r}")
            self.notes = list(dict.fromkeys(self.notes))
        self.sink.add("actions", (self.t(msg, log_t), y, p, src))


_FACTORIES: dict[str, Callable[[_Ctx], Converter]] = {
    "imu": ImuConverter,
    "depth": DepthConverter,
    "sonar": SonarConverter,
    "mag": MagConverter,
    "frames": FrameConverter,
    "cameras": CameraInfoConverter,
    "onboard_odom": lambda c: PoseConverter(c, "onboard_odom"),
    "ground_truth": lambda c: PoseConverter(c, "ground_truth"),
    "actions": ActionConverter,
}


def make_converter(
    table: str,
    *,
    topic: str,
    msgtype: str,
    config: IngestConfig,
    sink: Sink,
    camera: str | None = None,
    accel_units: str = "auto",
) -> Converter:
    """The converter of ``msgtype`` messages on ``topic`` into ``table``."""
    return _FACTORIES[table](_Ctx(topic, msgtype, config, sink, camera, accel_units))
