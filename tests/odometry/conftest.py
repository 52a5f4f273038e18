"""Shared builders of synthetic VO keyframes for the odometry tests."""

from __future__ import annotations

import numpy as np

from pipelines.odometry.vo import VOKeyframes


def line_keyframes(baselines: np.ndarray, tracked: np.ndarray, seed: int = 0) -> VOKeyframes:
    """Cameras moving along x over a scene 2 m below (camera axes = world). A tracked pair k
    holds the points in camera k in units of its baseline; an untracked one none, but the
    scene's ids carry on (the tracks survive the outage)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 2 + baselines.sum(), 400)  # along the track
    scene = np.c_[x, rng.uniform(-1, 1, 400), rng.uniform(1.8, 2.2, 400)]
    cams = np.c_[np.r_[0.0, np.cumsum(baselines)], np.zeros((len(baselines) + 1, 2))]
    n = len(cams)
    pts, ids = [np.zeros((0, 3))], [np.zeros(0, np.int64)]
    t_cam = np.zeros((n, 3))
    for k in range(1, n):
        b = baselines[k - 1]
        if not tracked[k]:
            pts.append(np.zeros((0, 3)))
            ids.append(np.zeros(0, np.int64))
            continue
        near = np.abs(scene[:, 0] - cams[k, 0]) < 1.2  # in view of camera k
        keep = np.flatnonzero(near & (rng.random(400) < 0.8))
        pts.append((scene[keep] - cams[k]) / b)
        ids.append(keep.astype(np.int64))
        t_cam[k] = (cams[k] - cams[k - 1]) / b
    z = np.zeros(n, np.int64)
    return VOKeyframes(
        t_ns=np.arange(n, dtype=np.int64), frame_idx=np.arange(n, dtype=np.int64),
        tracked=tracked.copy(), n_tracks=z.astype(np.int32), n_inliers=z.astype(np.int32),
        segment=z.astype(np.int32), r_cam=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(),
        t_cam=t_cam, points=pts, point_ids=ids,
    )  # fmt: skip
