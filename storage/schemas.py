"""Arrow schemas of every lake table (see docs/lake.md and the lake contract).

Column names, units and frames are API: times are int64 nanoseconds since the Unix epoch
(`t_ns`), positions metres in the per-log world frame (x east, y north, z up, z = -depth),
orientations unit quaternions scalar first (body FLU to world), body-frame vectors FLU.
Columns beyond the contract's are allowed and documented in docs/lake.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import pyarrow as pa

__all__ = ["TableSpec", "TABLES", "schema_of", "spec_of"]


@dataclass(frozen=True)
class TableSpec:
    """How one table is stored: its schema, partition key and sort key."""

    name: str
    schema: pa.Schema
    partition_by: str = "log_id"
    sort_by: tuple[str, ...] = ("t_ns",)
    doc: str = ""
    #: columns of the lake contract: a write without one of them is refused. Every other
    #: schema column is an extension, filled with nulls where a writer leaves it out.
    contract: tuple[str, ...] = ()

    @property
    def required(self) -> tuple[str, ...]:
        return self.contract or tuple(self.schema.names)


_f64 = pa.float64()
_i64 = pa.int64()
_i32 = pa.int32()
_i8 = pa.int8()
_str = pa.string()
_bool = pa.bool_()
_ts = pa.timestamp("us", tz="UTC")


def _s(*fields: tuple[str, pa.DataType]) -> pa.Schema:
    return pa.schema([pa.field(n, t) for n, t in fields])


def _pose_fields() -> list[tuple[str, pa.DataType]]:
    return [(c, _f64) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")]


_SPECS = [
    TableSpec(
        "logs",
        _s(
            ("log_id", _str),
            ("source_uri", _str),
            ("sha256", _str),
            ("bytes", _i64),
            ("start_ns", _i64),
            ("end_ns", _i64),
            ("n_messages", _i64),
            ("topics", pa.list_(_str)),
            ("status", _str),
            ("warnings", pa.list_(_str)),
            ("pipeline_version", _str),
            ("ingested_at", _ts),
            ("format", _str),
            ("n_converted", _i64),
            ("tables", pa.list_(_str)),
            ("metadata_json", _str),
            ("config_hash", _str),
        ),
        sort_by=(),
        doc="one row per ingested log",
    ),
    TableSpec(
        "imu",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("gx", _f64),
            ("gy", _f64),
            ("gz", _f64),
            ("ax", _f64),
            ("ay", _f64),
            ("az", _f64),
        ),
        doc="IMU sample: angular rate rad/s and specific force m/s^2 (gravity included), body FLU",
    ),
    TableSpec(
        "depth",
        _s(("log_id", _str), ("t_ns", _i64), ("pressure_pa", _f64), ("depth_m", _f64)),
        doc="absolute pressure Pa and depth m (positive down) below the surface",
    ),
    TableSpec(
        "sonar",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("range_m", _f64),
            ("valid", _bool),
            ("min_range_m", _f64),
            ("max_range_m", _f64),
            ("fov_rad", _f64),
        ),
        doc="single-beam sonar range m; valid=false outside [min_range, max_range] or non-finite",
    ),
    TableSpec(
        "mag",
        _s(("log_id", _str), ("t_ns", _i64), ("mx", _f64), ("my", _f64), ("mz", _f64)),
        doc="magnetic field tesla, body FLU",
    ),
    TableSpec(
        "cameras",
        _s(
            ("log_id", _str),
            ("camera", _str),
            ("t_ns", _i64),
            ("width", _i32),
            ("height", _i32),
            ("fx", _f64),
            ("fy", _f64),
            ("cx", _f64),
            ("cy", _f64),
            ("distortion_model", _str),
            ("d", pa.list_(_f64)),
        ),
        sort_by=("camera", "t_ns"),
        doc="one row per distinct calibration per camera (pixels)",
    ),
    TableSpec(
        "frames",
        _s(
            ("log_id", _str),
            ("camera", _str),
            ("t_ns", _i64),
            ("frame_idx", _i64),
            ("width", _i32),
            ("height", _i32),
            ("encoding", _str),
            ("image", pa.binary()),
        ),
        doc="camera image; encoding 'jpeg' or 'png' (compressed bytes as logged), frame_idx per camera",
    ),
    TableSpec(
        "actions",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("yaw_class", _i8),
            ("pitch_class", _i8),
            ("source", _str),
        ),
        doc="commanded action classes in {-3..3}; +yaw = turn left, +pitch = nose up",
    ),
    TableSpec(
        "onboard_odom",
        _s(("log_id", _str), ("t_ns", _i64), *_pose_fields()),
        doc="pose the robot estimated live (its world frame)",
    ),
    TableSpec(
        "ground_truth",
        _s(("log_id", _str), ("t_ns", _i64), *_pose_fields()),
        doc="true pose (simulated logs), world frame",
    ),
    TableSpec(
        "vo",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("tracked", _bool),
            ("n_points", _i32),
            ("scale_est", _f64),
            ("dx", _f64),
            ("dy", _f64),
            ("dz", _f64),
            ("dqw", _f64),
            ("dqx", _f64),
            ("dqy", _f64),
            ("dqz", _f64),
            ("n_tracks", _i32),
            ("n_inliers", _i32),
            ("source", _str),
            ("scale_raw", _f64),
            ("segment_id", _i32),
            ("frame_idx", _i64),
        ),
        doc="visual-odometry keyframe; body motion (FLU of the previous keyframe) since it, odometry units (each tracked pair has its own unit: its baseline); scale_est: that pair's sonar scale, odometry units per metre (metres = units / scale_est); scale_raw: the sonar estimate before any fallback; segment_id: run of consecutive tracked keyframes (-1 untracked)",
    ),
    TableSpec(
        "poses",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            *_pose_fields(),
            ("vx", _f64),
            ("vy", _f64),
            ("vz", _f64),
            ("sigma_x", _f64),
            ("sigma_y", _f64),
            ("sigma_z", _f64),
            ("vo_ok", _bool),
            ("solver", _str),
            ("pipeline_version", _str),
            ("kind", _str),
        ),
        sort_by=("kind", "t_ns"),
        doc="smoothed pose; kind 'frame' (at every front-camera frame) or 'rate' (fixed rate)",
    ),
    TableSpec(
        "samples",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("frame_idx", _i64),
            ("yaw_class", _i8),
            ("pitch_class", _i8),
            ("x", _f64),
            ("y", _f64),
            ("z", _f64),
            ("yaw", _f64),
            ("segment_id", _i32),
            ("step", _i32),
            ("sigma_xy", _f64),
            ("quality_ok", _bool),
            ("label_source", _str),
            ("action_source", _str),
        ),
        doc="training example: a front frame with its action and smoothed pose",
    ),
    TableSpec(
        "goals",
        _s(
            ("log_id", _str),
            ("t_ns", _i64),
            ("goal_t_ns", _i64),
            ("dt_steps", _i32),
            ("gx", _f64),
            ("gy", _f64),
            ("g_range", _f64),
            ("g_bearing", _f64),
            ("tau", _i32),
            ("seed", _i64),
            ("segment_id", _i32),
            ("k", _i32),
            ("negative", _bool),
            ("frame_idx", _i64),
            ("step", _i32),
            ("goal_frame_idx", _i64),
            ("goal_segment_id", _i32),
        ),
        sort_by=("t_ns", "k"),
        doc="hindsight-relabelled goal: displacement to a future pose, planar body frame at t_ns",
    ),
    TableSpec(
        "splits",
        _s(
            ("split_id", _str),
            ("log_id", _str),
            ("segment_id", _i32),
            ("split", _str),
            ("seed", _i64),
            ("by", _str),
        ),
        partition_by="split_id",
        sort_by=("log_id", "segment_id"),
        doc="train/validation assignment by log or by segment",
    ),
    TableSpec(
        "runs",
        _s(
            ("run_id", _str),
            ("kind", _str),
            ("config_hash", _str),
            ("data_hash", _str),
            ("seed", _i64),
            ("started_at", _ts),
            ("finished_at", _ts),
            ("metrics", _str),
            ("artifact_uri", _str),
            ("pipeline_version", _str),
            ("config_json", _str),
            ("code_version", _str),
        ),
        partition_by="run_id",
        sort_by=(),
        doc="training or evaluation run; metrics is a JSON object",
    ),
    TableSpec(
        "closed_loop",
        _s(
            ("eval_id", _str),
            ("episode", _i32),
            ("policy", _str),
            ("run_id", _str),
            ("seed", _i64),
            ("env", _str),
            ("mission", _str),
            ("start_x", _f64),
            ("start_y", _f64),
            ("start_yaw", _f64),
            ("goal_x", _f64),
            ("goal_y", _f64),
            ("reached", _bool),
            ("waypoints_reached", _i32),
            ("n_waypoints", _i32),
            ("collisions", _i32),
            ("time_s", _f64),
            ("path_m", _f64),
            ("coral_visible", _f64),
            ("out_of_support", _i32),
            ("end_reason", _str),
        ),
        partition_by="eval_id",
        sort_by=("episode",),
        doc="one row per closed-loop episode",
    ),
]

TABLES: dict[str, TableSpec] = {s.name: s for s in _SPECS}


def spec_of(table: str) -> TableSpec:
    """The spec of a table, or a clear error naming the known tables."""
    try:
        return TABLES[table]
    except KeyError:
        raise KeyError(
            f"unknown lake table {table!r}; known: {', '.join(sorted(TABLES))}"
        ) from None


def schema_of(table: str) -> pa.Schema:
    return spec_of(table).schema


_CONTRACT: dict[str, str] = {
    "logs": "log_id source_uri sha256 bytes start_ns end_ns n_messages topics status warnings pipeline_version ingested_at",
    "imu": "log_id t_ns gx gy gz ax ay az",
    "depth": "log_id t_ns pressure_pa depth_m",
    "sonar": "log_id t_ns range_m valid",
    "mag": "log_id t_ns mx my mz",
    "cameras": "log_id camera width height fx fy cx cy distortion_model d",
    "frames": "log_id camera t_ns frame_idx width height encoding image",
    "actions": "log_id t_ns yaw_class pitch_class source",
    "onboard_odom": "log_id t_ns x y z qw qx qy qz",
    "ground_truth": "log_id t_ns x y z qw qx qy qz",
    "vo": "log_id t_ns tracked n_points scale_est dx dy dz dqw dqx dqy dqz",
    "poses": "log_id t_ns x y z qw qx qy qz vx vy vz sigma_x sigma_y sigma_z vo_ok solver pipeline_version",
    "samples": "log_id t_ns frame_idx yaw_class pitch_class x y z yaw segment_id",
    "goals": "log_id t_ns goal_t_ns dt_steps gx gy g_range g_bearing tau seed",
    "runs": "run_id kind config_hash data_hash seed started_at finished_at metrics artifact_uri pipeline_version",
}

for _name, _cols in _CONTRACT.items():
    _spec = TABLES[_name]
    _missing = set(_cols.split()) - set(_spec.schema.names)
    assert not _missing, f"{_name}: contract columns missing from schema: {_missing}"
    TABLES[_name] = TableSpec(
        _spec.name, _spec.schema, _spec.partition_by, _spec.sort_by, _spec.doc, tuple(_cols.split())
    )
