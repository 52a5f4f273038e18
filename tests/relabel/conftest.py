"""Synthetic lakes for the relabel tests: real `frames`/`actions`/`poses` partitions.

A log is a unicycle at constant speed with piecewise-constant yaw rate, sampled at the 6 Hz
front-camera rate; images are tiny real JPEGs (cv2.imencode).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest

from storage import Lake

PERIOD_NS = 166_666_667  # 6 Hz
T0_NS = 1_700_000_000_000_000_000


def tiny_jpeg(seed: int) -> bytes:
    img = np.random.default_rng(seed).integers(0, 255, (8, 8, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


@dataclass
class SynthLog:
    """Ground truth of one synthetic log (what the lake partitions were made from)."""

    log_id: str
    t_ns: np.ndarray  # front frame times
    frame_idx: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    yaw_class: np.ndarray
    pitch_class: np.ndarray
    sigma: np.ndarray
    action_mask: np.ndarray = field(repr=False)
    pose_mask: np.ndarray = field(repr=False)


def write_log(
    lake: Lake,
    log_id: str,
    n: int,
    *,
    seed: int = 0,
    frame_gaps: tuple[tuple[int, int], ...] = (),
    action_gaps: tuple[tuple[int, int], ...] = (),
    pose_gaps: tuple[tuple[int, int], ...] = (),
    sigma: np.ndarray | None = None,
    action_lag_ns: int = 20_000_000,
    pitch_roll: bool = True,
) -> SynthLog:
    """Write frames (front + a few down), actions and poses (kind frame + rate) of one log.

    ``*_gaps`` are half-open index ranges [a, b) of the 6 Hz clock where that stream is absent
    (frames missing, or no action / no pose message).
    """
    rng = np.random.default_rng(seed)
    t = T0_NS + np.arange(n, dtype=np.int64) * PERIOD_NS + int(rng.integers(0, 10**6))
    frame_ok = np.ones(n, bool)
    for a, b in frame_gaps:
        frame_ok[a:b] = False
    act_ok = np.ones(n, bool)
    for a, b in action_gaps:
        act_ok[a:b] = False
    pose_ok = np.ones(n, bool)
    for a, b in pose_gaps:
        pose_ok[a:b] = False
    yaw_class = rng.integers(-3, 4, n).astype(np.int8)
    pitch_class = rng.integers(-3, 4, n).astype(np.int8)
    rate = 0.08 * yaw_class.astype(np.float64)
    dt = PERIOD_NS * 1e-9
    yaw = np.angle(np.exp(1j * (rng.uniform(-np.pi, np.pi) + np.cumsum(rate) * dt)))
    v = 0.41
    x = np.concatenate([[0.0], np.cumsum(v * np.cos(yaw[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(v * np.sin(yaw[:-1]) * dt)])
    pitch = rng.uniform(-0.3, 0.3, n) if pitch_roll else np.zeros(n)
    roll = rng.uniform(-0.2, 0.2, n) if pitch_roll else np.zeros(n)
    # ZYX: q = qz(yaw) * qy(pitch) * qx(roll)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    qw = cy * cp * cr + sy * sp * sr
    qx = cy * cp * sr - sy * sp * cr
    qy = cy * sp * cr + sy * cp * sr
    qz = sy * cp * cr - cy * sp * sr
    sig = np.full(n, 0.05) if sigma is None else np.asarray(sigma, np.float64)
    fidx = np.cumsum(frame_ok) - 1
    jpg = tiny_jpeg(seed)
    fi = np.flatnonzero(frame_ok)
    n_down = min(5, len(fi))
    frames = {
        "log_id": [log_id] * (len(fi) + n_down),
        "camera": ["front"] * len(fi) + ["down"] * n_down,
        "t_ns": np.concatenate([t[fi], t[fi[:n_down]] + 1]),
        "frame_idx": np.concatenate([fidx[fi], np.arange(n_down)]),
        "width": [8] * (len(fi) + n_down),
        "height": [8] * (len(fi) + n_down),
        "encoding": ["jpeg"] * (len(fi) + n_down),
        "image": [jpg] * (len(fi) + n_down),
    }
    ai = np.flatnonzero(act_ok)
    actions = {
        "log_id": [log_id] * len(ai),
        "t_ns": t[ai] + action_lag_ns,
        "yaw_class": yaw_class[ai],
        "pitch_class": pitch_class[ai],
        "source": ["exploration"] * len(ai),
    }
    pi = np.flatnonzero(pose_ok)
    rt = np.arange(t[0], t[-1], 50_000_000, dtype=np.int64)  # 20 Hz 'rate' rows
    rate_ok = np.ones(len(rt), bool)
    for a, b in pose_gaps:
        rate_ok &= ~((rt >= t[a] - PERIOD_NS) & (rt < t[min(b, n - 1)]))
    rt = rt[rate_ok]
    ri = np.clip(np.searchsorted(t, rt), 0, n - 1)
    idx = np.concatenate([pi, ri])
    poses = {
        "log_id": [log_id] * len(idx),
        "t_ns": np.concatenate([t[pi], rt]),
        **{c: a[idx] for c, a in (("x", x), ("y", y), ("z", -2.0 + 0 * x))},
        **{c: a[idx] for c, a in (("qw", qw), ("qx", qx), ("qy", qy), ("qz", qz))},
        **{c: np.zeros(len(idx)) for c in ("vx", "vy", "vz")},
        "sigma_x": sig[idx] / np.sqrt(2),
        "sigma_y": sig[idx] / np.sqrt(2),
        "sigma_z": sig[idx],
        "vo_ok": [True] * len(idx),
        "solver": ["synthetic"] * len(idx),
        "pipeline_version": ["test"] * len(idx),
        "kind": ["frame"] * len(pi) + ["rate"] * len(rt),
    }
    with lake.transaction() as tx:
        tx.write("frames", log_id, frames)
        tx.write("actions", log_id, actions)
        tx.write("poses", log_id, poses)
    return SynthLog(log_id, t, fidx, x, y, yaw, yaw_class, pitch_class, sig, act_ok, pose_ok)


@pytest.fixture
def lake_factory(tmp_path: Path) -> Callable[..., tuple[Lake, list[SynthLog]]]:
    """Build a lake of synthetic logs: ``lake_factory(n_logs=3, n=120, **write_log kwargs)``."""
    counter = iter(range(1000))

    def make(n_logs: int = 3, n: int = 120, **kw: object) -> tuple[Lake, list[SynthLog]]:
        lake = Lake(tmp_path / f"lake{next(counter)}")
        logs = [
            write_log(lake, f"{i:016x}", n, seed=i, **kw)  # type: ignore[arg-type]
            for i in range(n_logs)
        ]
        return lake, logs

    return make
