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
from typing import Any, ClassVar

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


_STAMP = ("header.stamp.sec", "header.stamp.nanosec")
_XYZ = ("x", "y", "z")


def _paths(prefix: str, names: tuple[str, ...] = _XYZ) -> tuple[str, ...]:
    return tuple(f"{prefix}.{n}" for n in names)


class Converter:
    """Feeds decoded messages of one topic into the sink; counts what it drops.

    ``feed`` takes a message object. Where :meth:`fields` names the fields it needs (header
    stamp first), the router may instead decode just those and call :meth:`feed_fields` with
    them as a tuple (no message objects); both paths give the same rows.
    """

    table = ""
    #: message type -> dotted field paths :meth:`feed_fields` takes (stamp sec, nanosec first)
    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, ctx: _Ctx) -> None:
        self.ctx = ctx
        self.sink = ctx.sink
        self.n_in = 0
        self.n_dropped = 0
        self.n_failed = 0
        self.first_error = ""
        self.notes: list[str] = []
        self._offset_checked = False

    def fields(self) -> tuple[str, ...] | None:
        """The fields :meth:`feed_fields` takes for this topic's type, or None."""
        return self.FIELDS.get(self.ctx.msgtype)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        raise NotImplementedError

    def t(self, msg: Any, log_t: int) -> int:
        return self._stamp(stamp_ns(msg, log_t), log_t)

    def t_of(self, sec: int, nanosec: int, log_t: int) -> int:
        """t_ns from a header stamp's integers (the log time where it is zero)."""
        t = sec * 1_000_000_000 + nanosec or log_t
        return t if self._offset_checked else self._stamp(t, log_t)

    def _stamp(self, t: int, log_t: int) -> int:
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

    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sensor_msgs/msg/Imu": (
            *_STAMP,
            *_paths("angular_velocity"),
            *_paths("linear_acceleration"),
        )
    }

    def feed(self, msg: Any, log_t: int) -> None:
        w, a = msg.angular_velocity, msg.linear_acceleration
        self._row((self.t(msg, log_t), w.x, w.y, w.z, a.x, a.y, a.z))

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        self._row((self.t_of(v[0], v[1], log_t), *v[2:]))

    def _row(self, row: tuple[Any, ...]) -> None:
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
    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sensor_msgs/msg/FluidPressure": (*_STAMP, "fluid_pressure")
    }

    def feed(self, msg: Any, log_t: int) -> None:
        p = float(msg.fluid_pressure)
        if not math.isfinite(p):
            self.n_dropped += 1
            return
        self._row(self.t(msg, log_t), p)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        p = float(v[2])
        if not math.isfinite(p):
            self.n_dropped += 1
            return
        self._row(self.t_of(v[0], v[1], log_t), p)

    def _row(self, t: int, p: float) -> None:
        c = self.ctx.config
        depth = (p - c.surface_pressure_pa) / (c.water_density_kg_m3 * c.gravity_m_s2)
        self.sink.add("depth", (t, p, depth))

    def finish(self) -> list[str]:
        if self.n_dropped:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.n_dropped} non-finite pressures dropped"
            )
        return super().finish()


class SonarConverter(Converter):
    table = "sonar"

    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sensor_msgs/msg/Range": (*_STAMP, "range", "min_range", "max_range", "field_of_view")
    }

    def feed(self, msg: Any, log_t: int) -> None:
        t = self.t(msg, log_t)
        self._row(t, msg.range, msg.min_range, msg.max_range, msg.field_of_view)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        self._row(self.t_of(v[0], v[1], log_t), v[2], v[3], v[4], v[5])

    def _row(self, t: int, r_: Any, lo_: Any, hi_: Any, fov_: Any) -> None:
        r, lo, hi, fov = float(r_), float(lo_), float(hi_), float(fov_)
        valid = math.isfinite(r) and lo <= r <= hi
        self.sink.add("sonar", (t, r, valid, lo, hi, fov))


class MagConverter(Converter):
    table = "mag"

    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sensor_msgs/msg/MagneticField": (*_STAMP, *_paths("magnetic_field"))
    }

    def feed(self, msg: Any, log_t: int) -> None:
        m = msg.magnetic_field
        self._row(self.t(msg, log_t), m.x, m.y, m.z)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        self._row(self.t_of(v[0], v[1], log_t), v[2], v[3], v[4])

    def _row(self, t: int, x_: Any, y_: Any, z_: Any) -> None:
        self.n_in += 1
        x, y, z = float(x_), float(y_), float(z_)
        if not _finite(x, y, z):
            self.n_dropped += 1
            return
        self.sink.add("mag", (t, x, y, z))

    def finish(self) -> list[str]:
        if self.n_dropped:
            self.notes.append(
                f"topic {self.ctx.topic!r}: {self.n_dropped} of {self.n_in} "
                "magnetometer sample(s) non-finite (NaN) and dropped"
            )
        return super().finish()


def _bytes_of(data: Any) -> bytes | memoryview:
    if isinstance(data, bytes):
        return data
    if isinstance(data, memoryview) and data.ndim == 1 and data.itemsize == 1:
        return data  # a view of the payload: copied once, into the frames column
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
        img: bytes | memoryview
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
        self.sink.add_image((self.camera, t, self.idx, w, h, enc, img), img)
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


def _pose_paths(prefix: str) -> tuple[str, ...]:
    return (
        *_STAMP,
        *_paths(f"{prefix}.position"),
        *_paths(f"{prefix}.orientation", ("w", "x", "y", "z")),
    )


class PoseConverter(Converter):
    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "nav_msgs/msg/Odometry": _pose_paths("pose.pose"),
        "geometry_msgs/msg/PoseWithCovarianceStamped": _pose_paths("pose.pose"),
        "geometry_msgs/msg/PoseStamped": _pose_paths("pose"),
    }

    def __init__(self, ctx: _Ctx, table: str) -> None:
        super().__init__(ctx)
        self.table = table

    def feed(self, msg: Any, log_t: int) -> None:
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        p, q = pose.position, pose.orientation
        row = (self.t(msg, log_t), p.x, p.y, p.z, q.w, q.x, q.y, q.z)
        self.sink.add(self.table, row)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        self.sink.add(self.table, (self.t_of(v[0], v[1], log_t), *v[2:]))


class ActionConverter(Converter):
    table = "actions"
    FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "nav2goal_msgs/msg/Action": (*_STAMP, "yaw_class", "pitch_class", "source")
    }

    def feed(self, msg: Any, log_t: int) -> None:
        self._row(self.t(msg, log_t), msg.yaw_class, msg.pitch_class, msg.source)

    def feed_fields(self, v: tuple[Any, ...], log_t: int) -> None:
        self._row(self.t_of(v[0], v[1], log_t), v[2], v[3], v[4])

    def _row(self, t: int, y_: Any, p_: Any, src_: Any) -> None:
        y, p, src = int(y_), int(p_), str(src_)
        if not (-3 <= y <= 3 and -3 <= p <= 3):
            raise ValueError(f"action classes ({y}, {p}) outside -3..3")
        if src not in _ACTION_SOURCES:
            self.notes.append(f"topic {self.ctx.topic!r}: unknown action source {src!r}")
            self.notes = list(dict.fromkeys(self.notes))
        self.sink.add("actions", (t, y, p, src))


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
