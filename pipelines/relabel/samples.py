"""Samples: front frames joined with actions (or human labels) and poses, cut into segments.

Pure: polars DataFrames of one log in, the ``samples`` rows out. Times are int64 ns; poses are
world-frame metres; ``yaw`` is the heading about world z in radians, anticlockwise from east,
in (-pi, pi].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from pipelines.relabel.collisions import cut_mask
from pipelines.relabel.config import JoinConfig
from pipelines.relabel.errors import LabelFileError

__all__ = ["SampleReport", "build_samples", "segment_breaks", "yaw_from_quaternion"]

SAMPLE_COLUMNS = (
    "log_id", "t_ns", "frame_idx", "yaw_class", "pitch_class", "x", "y", "z", "yaw",
    "segment_id", "step", "sigma_xy", "quality_ok", "label_source", "action_source",
)  # fmt: skip


@dataclass(frozen=True)
class SampleReport:
    """What the join of one log kept and dropped (counts of front frames and labels)."""

    log_id: str
    n_frames: int
    n_samples: int
    dropped_no_action: int
    dropped_no_pose: int
    n_segments: int
    dropped_collision: int
    n_labelled: int
    labels_unmatched: int
    n_quality_ok: int


def yaw_from_quaternion(
    qw: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray
) -> np.ndarray:
    """Heading (radians, anticlockwise from world +x, in (-pi, pi]) of body +x.

    The angle of the body x axis projected on the world xy plane, for body-to-world
    quaternions (scalar first, any norm).
    """
    qw, qx, qy, qz = (np.asarray(a, np.float64) for a in (qw, qx, qy, qz))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return np.where(yaw <= -np.pi, np.pi, yaw)


def _gap_midpoints(times: np.ndarray, max_gap_ns: int) -> np.ndarray:
    t = np.unique(np.asarray(times, np.int64))
    if len(t) < 2:
        return np.empty(0, np.int64)
    big = np.diff(t) > max_gap_ns
    return t[:-1][big] + (t[1:][big] - t[:-1][big]) // 2


def segment_breaks(t_ns: np.ndarray, streams: list[np.ndarray], max_gap_ns: int) -> np.ndarray:
    """Bool per sample: true where a new segment starts (always at sample 0).

    A segment ends between consecutive samples t[i-1] < t[i] when they are more than
    ``max_gap_ns`` apart, or when any stream (frames, actions, poses timestamps) has a gap
    longer than ``max_gap_ns`` whose midpoint lies in (t[i-1], t[i]] (the midpoint, so that a
    stream lagging the frames, as actions do, cuts once, not on both sides of a sample).
    """
    t = np.asarray(t_ns, np.int64)
    n = len(t)
    brk = np.zeros(n, bool)
    if n == 0:
        return brk
    brk[0] = True
    brk[1:] = np.diff(t) > max_gap_ns
    for s in streams:
        mids = _gap_midpoints(s, max_gap_ns)
        if len(mids):
            cnt = np.searchsorted(mids, t, side="right")
            brk[1:] |= cnt[1:] != cnt[:-1]
    return brk


def _apply_labels(
    fr: pl.DataFrame, labels: pl.DataFrame | None, tol: int
) -> tuple[pl.DataFrame, int]:
    """Add label_yaw/label_pitch to frames; returns them and the count of unmatched labels."""
    if labels is None or labels.height == 0:
        return fr.with_columns(
            pl.lit(None, pl.Int8).alias("label_yaw"), pl.lit(None, pl.Int8).alias("label_pitch")
        ), 0
    lab = labels.select(
        *([c for c in ("frame_idx", "t_ns") if c in labels.columns]),
        pl.col("yaw_class").cast(pl.Int8).alias("label_yaw"),
        pl.col("pitch_class").cast(pl.Int8).alias("label_pitch"),
    )
    if "frame_idx" in lab.columns:
        lab = lab.drop("t_ns", strict=False)
        out = fr.join(lab, on="frame_idx", how="left")
        matched = fr.join(lab, on="frame_idx", how="semi").height
        return out, lab.height - matched
    lab = lab.sort("t_ns").with_columns(pl.col("t_ns").alias("label_t_ns"))
    out = fr.join_asof(lab, on="t_ns", strategy="nearest", tolerance=tol)
    dup = out.filter(pl.col("label_t_ns").is_not_null()).select(
        pl.col("label_t_ns").is_duplicated().any()
    )
    if dup.item():
        raise LabelFileError(
            f"labels: one label t_ns matches several frames within {tol} ns; use frame_idx"
        )
    n_matched = out["label_t_ns"].drop_nulls().n_unique()
    return out.drop("label_t_ns"), lab.height - n_matched


def build_samples(
    log_id: str,
    frames: pl.DataFrame,
    actions: pl.DataFrame,
    poses: pl.DataFrame,
    config: JoinConfig,
    labels: pl.DataFrame | None = None,
    collisions_ns: np.ndarray | None = None,
) -> tuple[pl.DataFrame, SampleReport]:
    """One row per front frame of ``log_id`` with its action and pose (the ``samples`` rows).

    ``frames``: ``t_ns, frame_idx`` of the configured camera; ``actions``: ``t_ns, yaw_class,
    pitch_class, source``; ``poses``: ``t_ns, x, y, z, qw, qx, qy, qz, sigma_x, sigma_y`` of
    the configured kind; ``labels`` (optional, this log's rows): ``frame_idx`` or ``t_ns``
    with ``yaw_class, pitch_class``, overriding the logged action's ``config.label_heads``
    (the others kept as logged; ``label_source`` = 'label'). Frames with neither action nor
    label within tolerance (with one head labelled: with no logged action), or with no finite
    pose within tolerance, are dropped. ``collisions_ns``: the log's logged collision times;
    with ``config.collision_cut_s`` the frames around each are dropped and their segment split
    there. Output sorted by ``t_ns``.
    """
    fr = frames.select(pl.col("t_ns").cast(pl.Int64), pl.col("frame_idx").cast(pl.Int64))
    fr = fr.sort("t_ns").unique("t_ns", keep="first", maintain_order=True)
    n_frames = fr.height
    fr, unmatched = _apply_labels(fr, labels, config.label_tolerance_ns)
    act = actions.select(
        pl.col("t_ns").cast(pl.Int64),
        pl.col("yaw_class").cast(pl.Int8).alias("act_yaw"),
        pl.col("pitch_class").cast(pl.Int8).alias("act_pitch"),
        pl.col("source").cast(pl.String).alias("action_source"),
    ).sort("t_ns")
    ps = (
        poses.select("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz", "sigma_x", "sigma_y")
        .with_columns(pl.col("t_ns").cast(pl.Int64))
        .sort("t_ns")
        .with_columns(pl.lit(True).alias("_has_pose"))
    )
    df = fr.join_asof(
        act, on="t_ns", strategy=config.action_strategy, tolerance=config.action_tolerance_ns
    ).join_asof(ps, on="t_ns", strategy="nearest", tolerance=config.pose_tolerance_ns)
    labelled = pl.col("label_yaw").is_not_null() & pl.col("label_pitch").is_not_null()
    both = set(config.label_heads) == {"yaw", "pitch"}
    has_action = (labelled if both else pl.lit(False)) | pl.col("act_yaw").is_not_null()
    label_yaw = labelled & pl.lit("yaw" in config.label_heads)
    label_pitch = labelled & pl.lit("pitch" in config.label_heads)
    yaw = yaw_from_quaternion(*(df[c].to_numpy() for c in ("qw", "qx", "qy", "qz")))
    df = df.with_columns(pl.Series("yaw", yaw, pl.Float64).fill_nan(None))
    finite = pl.col("_has_pose").is_not_null() & pl.all_horizontal(
        pl.col(c).is_finite() & pl.col(c).is_not_null() for c in ("x", "y", "z", "yaw")
    )
    n_no_action = df.filter(~has_action).height
    n_no_pose = df.filter(has_action & ~finite).height
    label_times = df.filter(labelled)["t_ns"].to_numpy() if both else np.empty(0, np.int64)
    action_times = np.concatenate([act["t_ns"].to_numpy(), label_times])
    df = df.filter(has_action & finite)
    before_ns, after_ns = (int(round(v * 1e9)) for v in config.collision_cut_s)
    coll = np.asarray(collisions_ns if collisions_ns is not None else [], dtype=np.int64)
    cut = cut_mask(df["t_ns"].to_numpy(), coll, before_ns, after_ns)
    n_cut = int(cut.sum())
    kept = np.flatnonzero(~cut)  # row positions before the cut
    df = df.filter(pl.Series(~cut))

    t = df["t_ns"].to_numpy()
    brk = segment_breaks(
        t, [fr["t_ns"].to_numpy(), action_times, ps["t_ns"].to_numpy()], config.max_gap_ns
    )
    brk[1:] |= np.diff(kept) > 1  # a dropped stretch between two samples ends the segment
    seg = np.cumsum(brk, dtype=np.int64) - 1
    first = np.flatnonzero(brk)
    step = np.arange(len(t), dtype=np.int64) - (first[seg] if len(t) else 0)
    sigma_xy = (pl.col("sigma_x") ** 2 + pl.col("sigma_y") ** 2).sqrt()
    out = df.with_columns(
        pl.lit(log_id, pl.String).alias("log_id"),
        pl.when(label_yaw).then("label_yaw").otherwise("act_yaw").alias("yaw_class"),
        pl.when(label_pitch).then("label_pitch").otherwise("act_pitch").alias("pitch_class"),
        pl.Series("segment_id", seg, pl.Int32),
        pl.Series("step", step, pl.Int32),
        sigma_xy.alias("sigma_xy"),
        pl.when(labelled).then(pl.lit("label")).otherwise(pl.lit("action")).alias("label_source"),
    ).with_columns(
        pl.when(pl.col("sigma_xy").is_null() | pl.col("sigma_xy").is_nan())
        .then(pl.lit(config.missing_sigma_ok))
        .otherwise(pl.col("sigma_xy") <= config.max_sigma_xy_m)
        .alias("quality_ok")
    )
    out = out.select(SAMPLE_COLUMNS)
    report = SampleReport(
        log_id=log_id,
        n_frames=n_frames,
        n_samples=out.height,
        dropped_no_action=n_no_action,
        dropped_no_pose=n_no_pose,
        n_segments=int(len(first)),
        dropped_collision=n_cut,
        n_labelled=int(out.filter(pl.col("label_source") == "label").height),
        labels_unmatched=unmatched,
        n_quality_ok=int(out["quality_ok"].sum()),
    )
    return out, report
