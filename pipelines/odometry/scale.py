"""Sonar scale of monocular VO, as the paper's State Estimation section.

``s_hat_t = mean_{p in S_t} |p| / r_t`` with ``S_t`` the triangulated points (camera frame,
odometry units) within the sonar cone ``arccos(p.z / |p|) <= alpha`` and ``r_t`` the valid
sonar range (m) at the keyframe's time. So s is **odometry units per metre**: metres = units / s.
Every VO pair has its own unit (its baseline, see vo.py), so each keyframe's scale stands on its
own: the paper's smoothing over H estimates needs one unit across keyframes, which scale
chaining gave only with drift (and a trailing mean lags it); independent per-pair errors
average out in the factor graph instead.

The sonar returns the NEAREST terrain in its cone while the paper averages |p| over the cone:
over flat ground at altitude h the cone mean is about 1.08 h (points uniform over the cone's
footprint), so the paper's ratio overestimates s by several percent. ``estimator='nearest'``
uses a low percentile of |p| instead, which models the sensor; 'paper' keeps the paper's mean.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipelines.odometry.config import ScaleConfig

__all__ = ["cone_points", "keyframe_scales", "scale_estimate", "sonar_at"]

F64 = NDArray[np.float64]


def cone_points(points_cam: F64, half_angle_rad: float) -> F64:
    """Points (n, 3, camera frame) within ``half_angle_rad`` of the optical axis (0, 0, 1)."""
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    nrm = np.linalg.norm(p, axis=1)
    ok = nrm > 0
    cosang = np.where(ok, p[:, 2] / np.where(ok, nrm, 1.0), -1.0)
    out: F64 = p[cosang >= np.cos(half_angle_rad)]
    return out


def scale_estimate(points_cam: F64, range_m: float, cfg: ScaleConfig = ScaleConfig()) -> float:  # noqa: B008
    """One estimate s_hat (units per metre), NaN without a valid range or enough cone points."""
    if not np.isfinite(range_m) or range_m <= 0:
        return float("nan")
    s = cone_points(points_cam, np.radians(cfg.half_angle_deg))
    if len(s) < cfg.min_cone_points:
        return float("nan")
    d = np.linalg.norm(s, axis=1)
    stat = np.mean(d) if cfg.estimator == "paper" else np.percentile(d, cfg.nearest_percentile)
    return float(stat / range_m)


def sonar_at(t: F64, sonar_t: F64, sonar_r: F64, max_gap_s: float) -> F64:
    """Sonar range (m) at times ``t`` (s): linear between the valid readings that bracket each
    time when both lie within ``max_gap_s``, else the nearest within ``max_gap_s``, else NaN."""
    out = np.full(len(t), np.nan)
    if len(sonar_t) == 0:
        return out
    j = np.clip(np.searchsorted(sonar_t, t), 1, max(len(sonar_t) - 1, 1))
    i = j - 1
    ta, tb = sonar_t[i], sonar_t[np.minimum(j, len(sonar_t) - 1)]
    ra, rb = sonar_r[i], sonar_r[np.minimum(j, len(sonar_r) - 1)]
    both = (t - ta <= max_gap_s) & (tb - t <= max_gap_s) & (tb > ta) & (ta <= t) & (t <= tb)
    w = np.where(both, (t - ta) / np.where(tb > ta, tb - ta, 1.0), 0.0)
    out[both] = (ra + w * (rb - ra))[both]
    da, db = np.abs(t - ta), np.abs(tb - t)
    near = np.where(da <= db, ra, rb)
    dn = np.minimum(da, db)
    rest = ~both & (dn <= max_gap_s)
    out[rest] = near[rest]
    return out


def keyframe_scales(
    points: list[F64],
    tracked: NDArray[np.bool_],
    range_m: F64,
    cfg: ScaleConfig = ScaleConfig(),  # noqa: B008
) -> F64:
    """s_hat per keyframe (units of that pair per metre): NaN where untracked or no estimate."""
    out = np.full(len(points), np.nan)
    for k in np.flatnonzero(tracked):
        out[k] = scale_estimate(points[k], float(range_m[k]), cfg)
    return out
