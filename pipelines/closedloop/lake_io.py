"""The closed-loop stage's only contact with the lake: trajectories for missions, the logged
frames and poses a Replay needs, a log's world metadata, and the ``closed_loop`` table."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipelines.closedloop.errors import MissionError, ReplayError
from pipelines.closedloop.missions import Trajectory
from pipelines.relabel.collisions import collision_times_ns, cut_mask, log_metadata
from storage import Lake

__all__ = [
    "ReplayData",
    "collision_times_ns",
    "log_collisions",
    "read_diversity_inputs",
    "log_metadata",
    "read_replay_data",
    "read_trajectories",
    "write_closed_loop",
]


def _yaw(qw: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return out


def _pitch(qw: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """Nose-up pitch (rad) of body +x above the world's horizontal plane."""
    s = np.clip(2.0 * (qx * qz - qw * qy), -1.0, 1.0)
    out: np.ndarray = np.arcsin(s)
    return out


def _gt_at(lake: Lake, log_id: str, t_ns: np.ndarray) -> dict[str, np.ndarray] | None:
    gt = lake.scan("ground_truth", log_id).select("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz")
    g = gt.collect()
    if g.height == 0:
        return None
    tg = g["t_ns"].to_numpy()
    i = np.clip(np.searchsorted(tg, t_ns), 1, len(tg) - 1)
    i = np.where(np.abs(tg[i - 1] - t_ns) <= np.abs(tg[i] - t_ns), i - 1, i)
    return {c: g[c].to_numpy()[i] for c in ("x", "y", "z", "qw", "qx", "qy", "qz")}


def read_trajectories(
    lake_root: str | Path,
    log_ids: list[str] | None = None,
    *,
    frame: str = "samples",
    collision_cut_s: tuple[float, float] = (0.0, 0.0),
) -> list[Trajectory]:
    """One trajectory per (log, segment) of the ``samples`` table: positions and headings in
    the log's smoothed frame (``frame="samples"``), or the ground truth at the same times, in
    the simulator's world frame (``frame="ground_truth"``, simulated logs).

    ``collision_cut_s = (before, after)``: the samples from ``before`` seconds ahead of each
    logged collision to ``after`` seconds past it are left out and the segment is split there
    (a stretch that ended in the terrain was flown, but not safely)."""
    lake = Lake(lake_root)
    before_ns, after_ns = (int(round(v * 1e9)) for v in collision_cut_s)
    logs = log_ids if log_ids is not None else lake.keys("samples")
    out: list[Trajectory] = []
    for log_id in logs:
        s = (
            lake.scan("samples", log_id)
            .select("t_ns", "x", "y", "yaw", "segment_id")
            .sort("t_ns")
            .collect()
        )
        if s.height == 0:
            continue
        t = s["t_ns"].to_numpy()
        if frame == "ground_truth":
            g = _gt_at(lake, log_id, t)
            if g is None:
                raise MissionError(f"log {log_id}: no ground_truth for frame='ground_truth'")
            xy = np.column_stack([g["x"], g["y"]])
            yaw = _yaw(g["qw"], g["qx"], g["qy"], g["qz"])
        else:
            xy = np.column_stack([s["x"].to_numpy(), s["y"].to_numpy()])
            yaw = s["yaw"].to_numpy()
        seg = s["segment_id"].to_numpy()
        cut = cut_mask(t, collision_times_ns(lake, log_id), before_ns, after_ns)
        for sid in np.unique(seg):
            idx = np.flatnonzero((seg == sid) & ~cut)
            pieces = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            for j, p in enumerate(q for q in pieces if len(q)):
                name = f"{log_id}/{int(sid)}" if j == 0 else f"{log_id}/{int(sid)}.{j}"
                out.append(Trajectory(xy[p], yaw[p], name))
    return out


@dataclass
class ReplayData:
    """Logged front frames with the pose each was taken at (world metres, radians).

    ``images`` holds the encoded bytes (JPEG/PNG as logged); ``gt_*`` the true pose per frame
    (simulated logs, NaN otherwise) for the coral fraction; ``metadata`` the first log's.
    """

    log_ids: np.ndarray
    frame_idx: np.ndarray
    xy: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    images: list[bytes]
    width: int
    height: int
    gt_position: np.ndarray
    gt_yaw: np.ndarray
    gt_pitch: np.ndarray
    metadata: dict[str, Any]


def read_replay_data(
    lake_root: str | Path, log_ids: list[str] | None = None, *, pose_source: str = "samples"
) -> ReplayData:
    """Front frames of the logs joined with their poses: the ``samples`` poses (any log), or
    the ground truth at the frame times (``pose_source="ground_truth"``)."""
    lake = Lake(lake_root)
    logs = log_ids if log_ids is not None else lake.keys("frames")
    if not logs:
        raise ReplayError(f"{lake.root}: no frames to replay")
    parts: list[dict[str, Any]] = []
    for log_id in logs:
        fr = (
            lake.scan("frames", log_id)
            .filter(pl.col("camera") == "front")
            .select("t_ns", "frame_idx", "width", "height", "image")
            .sort("t_ns")
            .collect()
        )
        if fr.height == 0:
            raise ReplayError(f"log {log_id}: no front frames in the lake")
        t = fr["t_ns"].to_numpy()
        gt = _gt_at(lake, log_id, t)
        if pose_source == "ground_truth":
            if gt is None:
                raise ReplayError(f"log {log_id}: pose_source='ground_truth' but no ground_truth")
            xy = np.column_stack([gt["x"], gt["y"]])
            z = gt["z"]
            yaw = _yaw(gt["qw"], gt["qx"], gt["qy"], gt["qz"])
            keep = np.ones(len(t), bool)
        else:
            s = lake.scan("samples", log_id).select("frame_idx", "x", "y", "z", "yaw").collect()
            if s.height == 0:
                raise ReplayError(f"log {log_id}: no samples (run relabel, or use ground_truth)")
            j = fr.select("frame_idx").with_row_index("row").join(s, on="frame_idx", how="inner")
            keep = np.zeros(len(t), bool)
            rows = j["row"].to_numpy()
            keep[rows] = True
            order = np.argsort(rows)
            xy = np.column_stack([j["x"].to_numpy()[order], j["y"].to_numpy()[order]])
            z, yaw = j["z"].to_numpy()[order], j["yaw"].to_numpy()[order]
        n = int(keep.sum())
        if gt is not None:
            gpos = np.column_stack([gt["x"], gt["y"], gt["z"]])[keep]
            gyaw = _yaw(gt["qw"], gt["qx"], gt["qy"], gt["qz"])[keep]
            gpitch = _pitch(gt["qw"], gt["qx"], gt["qy"], gt["qz"])[keep]
        else:
            gpos, gyaw, gpitch = np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan)
        imgs = [b for b, k in zip(fr["image"].to_list(), keep, strict=True) if k]
        parts.append(
            {
                "log_ids": np.full(n, log_id, dtype=object),
                "frame_idx": fr["frame_idx"].to_numpy()[keep],
                "xy": xy, "z": z, "yaw": yaw, "images": imgs,
                "gt_position": gpos, "gt_yaw": gyaw, "gt_pitch": gpitch,
                "width": int(fr["width"][0]), "height": int(fr["height"][0]),
            }
        )  # fmt: skip
    cat = {k: np.concatenate([p[k] for p in parts]) for k in ("log_ids", "frame_idx", "z", "yaw")}
    return ReplayData(
        log_ids=cat["log_ids"],
        frame_idx=cat["frame_idx"],
        xy=np.vstack([p["xy"] for p in parts]),
        z=cat["z"],
        yaw=cat["yaw"],
        images=[b for p in parts for b in p["images"]],
        width=parts[0]["width"],
        height=parts[0]["height"],
        gt_position=np.vstack([p["gt_position"] for p in parts]),
        gt_yaw=np.concatenate([p["gt_yaw"] for p in parts]),
        gt_pitch=np.concatenate([p["gt_pitch"] for p in parts]),
        metadata=log_metadata(lake, logs[0]),
    )


def read_diversity_inputs(lake_root: str | Path, horizon: int = 30) -> dict[str, np.ndarray]:
    """Headings, yaw classes and turn rates (rad/s, within segments) of ``samples``, goal
    bearings of ``goals``, and the bearing from every sample to the sample ``horizon`` steps
    later in its segment (``horizon_bearing``, rad, body frame), over every log of the lake."""
    lake = Lake(lake_root)
    s = (
        lake.scan("samples")
        .select("log_id", "segment_id", "t_ns", "x", "y", "yaw", "yaw_class")
        .sort("log_id", "segment_id", "t_ns")
        .collect()
    )
    g = lake.scan("goals").select("g_bearing").collect()
    yaw = s["yaw"].to_numpy()
    same = (s["log_id"].to_numpy()[1:] == s["log_id"].to_numpy()[:-1]) & (
        s["segment_id"].to_numpy()[1:] == s["segment_id"].to_numpy()[:-1]
    )
    dt = np.diff(s["t_ns"].to_numpy()) * 1e-9
    dyaw = np.angle(np.exp(1j * np.diff(yaw)))
    ok = same & (dt > 0)
    x, y = s["x"].to_numpy(), s["y"].to_numpy()
    key = (
        s["log_id"].to_numpy().astype(str).astype(object)
        + "/"
        + s["segment_id"].to_numpy().astype(str)
    )
    hb: list[np.ndarray] = []
    if len(yaw) > horizon:
        i = np.arange(len(yaw) - horizon)
        j = i + horizon
        m = key[i] == key[j]
        dx, dy = x[j[m]] - x[i[m]], y[j[m]] - y[i[m]]
        hb.append(np.arctan2(dy, dx) - yaw[i[m]])
    horizon_bearing = np.angle(np.exp(1j * np.concatenate(hb))) if hb else np.empty(0)
    return {
        "horizon_bearing": horizon_bearing,
        "yaw": yaw,
        "g_bearing": g["g_bearing"].to_numpy(),
        "yaw_class": s["yaw_class"].to_numpy(),
        "turn_rate": dyaw[ok] / dt[ok],
    }


def log_collisions(lake_root: str | Path, kinds: tuple[str, ...] | None = None) -> dict[str, int]:
    """Collisions (of ``kinds``, None: all) per simulated log (from its ``nav2goal.run``
    metadata), by log id."""
    lake = Lake(lake_root)
    return {log_id: len(collision_times_ns(lake, log_id, kinds)) for log_id in lake.keys("logs")}


def write_closed_loop(lake_root: str | Path, eval_id: str, rows: list[dict[str, Any]]) -> int:
    """Replace partition ``eval_id`` of ``closed_loop`` with one row per episode."""
    data = {k: [r[k] for r in rows] for k in rows[0]} if rows else {}
    return Lake(lake_root).write_partition(
        "closed_loop", eval_id, {"eval_id": [eval_id] * len(rows), **data}
    )
