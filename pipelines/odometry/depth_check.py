"""The depth sensor as a check on the VO's translation directions (issue 4).

A monocular pair's direction is weakest along the down camera's optical axis, the world's
vertical: with few tracks and little parallax a pair can read forward motion as a climb (a
10-minute surge log had a run of six pairs whose directions put 22-98 mm of vertical motion
into 120-140 mm baselines while the robot swam level). The depth sensor measures that component
directly (a few millimetres of noise), and the smoothed poses give each pair's metric length,
so the vertical motion a pair's direction implies can be checked against depth without the
sonar's scale. A pair that contradicts it invents motion: it is no longer counted as tracked,
and the graph bridges it as it bridges any VO outage (docs/odometry.md, "The depth sensor as
a check on the VO's directions").
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from pipelines.odometry.config import ScaleConfig
from pipelines.odometry.geometry import R_BC_DOWN
from pipelines.odometry.vo import VOKeyframes

__all__ = ["check_directions", "depth_noise", "vertical_residuals", "untrack"]

F64 = NDArray[np.float64]


def depth_noise(depth_m: F64) -> float:
    """The depth sensor's white noise (m, 1-sigma) from its own samples: the robust spread of
    their second differences (6 sigma^2 for white noise; the motion's share is small at a
    pressure sensor's rate). NaN with fewer than 10 samples."""
    d = np.asarray(depth_m, dtype=np.float64)
    d = d[np.isfinite(d)]
    if len(d) < 10:
        return float("nan")
    d2 = d[2:] - 2 * d[1:-1] + d[:-2]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def vertical_residuals(kf: VOKeyframes, r_wb: F64, p: F64, depth_m: F64) -> F64:
    """Per pair k-1 -> k (row 0 NaN): the vertical motion (m, world z up) that the pair's VO
    direction implies over the poses' displacement, minus the depth sensor's.

    ``r_wb`` (n, 3, 3) body-to-world rotations and ``p`` (n, 3) world positions (m) of the
    keyframes, from a solved graph; ``depth_m`` (n,) depth at the keyframes (m, positive
    down). NaN where the pair is not tracked or either depth is missing.
    """
    n = len(kf.t_ns)
    out = np.full(n, np.nan)
    if n < 2:
        return out
    w = np.einsum("nij,jk,nk->ni", r_wb[:-1], R_BC_DOWN, kf.t_cam[1:])  # world axes, units
    norm = np.linalg.norm(w, axis=1)
    ok = np.asarray(kf.tracked[1:], bool) & (norm > 0)
    up = np.where(ok, w[:, 2] / np.where(ok, norm, 1.0), np.nan)  # the direction's z share
    length = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dz = -(depth_m[1:] - depth_m[:-1])
    out[1:] = up * length - dz
    return out


def untrack(kf: VOKeyframes, bad: NDArray[np.bool_]) -> VOKeyframes:
    """``kf`` with the pairs ``bad`` untracked as the VO untracks a pair (no motion, no points)
    and the runs of tracked keyframes (``segment``) numbered again."""
    bad = np.asarray(bad, bool) & np.asarray(kf.tracked, bool)
    if not bad.any():
        return kf
    tracked = np.asarray(kf.tracked, bool) & ~bad
    starts = tracked & ~np.r_[False, tracked[:-1]]
    segment = np.where(tracked, np.cumsum(starts) - 1, -1).astype(np.int32)
    r_cam, t_cam = kf.r_cam.copy(), kf.t_cam.copy()
    r_cam[bad], t_cam[bad] = np.eye(3), 0.0
    idx = np.flatnonzero(bad)
    points, point_ids = list(kf.points), list(kf.point_ids)
    for k in idx:
        points[k] = np.zeros((0, 3))
        point_ids[k] = np.zeros(0, np.int64)
    n_inliers = np.where(bad, 0, kf.n_inliers).astype(np.int32)
    sigma = None if kf.ratio_sigma is None else np.where(bad, np.nan, kf.ratio_sigma)
    return replace(kf, tracked=tracked, segment=segment, r_cam=r_cam, t_cam=t_cam,
                   points=points, point_ids=point_ids, n_inliers=n_inliers,
                   ratio_sigma=sigma)  # fmt: skip


def check_directions(
    kf: VOKeyframes, r_wb: F64, p: F64, depth_m: F64, noise_m: float, cfg: ScaleConfig
) -> tuple[NDArray[np.bool_], float, bool]:
    """The tracked pairs whose :func:`vertical_residuals` exceed the tolerance:
    ``cfg.depth_check_sigmas`` sigmas of a depth difference (``noise_m`` the sensor's white
    noise, m), at least ``cfg.depth_check_m``. Returns (the pairs that failed, the tolerance in
    m, whether the failure is systematic: more than ``cfg.depth_check_max_frac`` of the tracked
    pairs, and more than 10, so not broken pairs to untrack). Nothing fails without a measured
    noise or with 0 sigmas."""
    tol = max(cfg.depth_check_m, cfg.depth_check_sigmas * float(np.sqrt(2.0)) * noise_m)
    if cfg.depth_check_sigmas <= 0 or not np.isfinite(tol):
        return np.zeros(len(kf.t_ns), bool), tol, False
    res = vertical_residuals(kf, r_wb, p, depth_m)
    bad = np.isfinite(res) & (np.abs(res) > tol)
    systematic = bool(bad.sum() > max(cfg.depth_check_max_frac * int(np.sum(kf.tracked)), 10))
    return bad, tol, systematic
