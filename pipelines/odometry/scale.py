"""Sonar scale of monocular VO, as the paper's State Estimation section.

``s_hat_t = mean_{p in S_t} |p| / r_t`` with ``S_t`` the triangulated points (camera frame,
odometry units) within the sonar cone ``arccos(p.z / |p|) <= alpha`` and ``r_t`` the latest
valid sonar range (m). So s is **odometry units per metre**: metres = units / s. The smoothed
``s_tilde`` is the mean of the last H estimates of the same VO segment (one scale per segment).

The sonar returns the NEAREST terrain in its cone while the paper averages |p| over the cone:
over flat ground at altitude h the cone mean is about 1.08 h (points uniform over the cone's
footprint), so the paper's ratio overestimates s by several percent. ``estimator='nearest'``
uses a low percentile of |p| instead, which models the sensor; 'paper' keeps the paper's mean.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipelines.odometry.config import ScaleConfig

__all__ = ["cone_points", "scale_estimate", "smooth_scales"]

F64 = NDArray[np.float64]


def cone_points(points_cam: F64, half_angle_rad: float) -> F64:
    """Points (n, 3, camera frame) within ``half_angle_rad`` of the optical axis (0, 0, 1)."""
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    nrm = np.linalg.norm(p, axis=1)
    ok = nrm > 0
    cosang = np.where(ok, p[:, 2] / np.where(ok, nrm, 1.0), -1.0)
    return p[cosang >= np.cos(half_angle_rad)]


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


def smooth_scales(raw: F64, segment: NDArray[np.int32], horizon: int) -> F64:
    """Mean of the last ``horizon`` finite estimates within each segment (NaN before the first).

    Keyframes of a segment before its first estimate take that first smoothed value (offline
    we may look ahead); a segment with no estimate stays NaN.
    """
    out = np.full(len(raw), np.nan)
    for seg in np.unique(segment):
        if seg < 0:
            continue
        idx = np.flatnonzero(segment == seg)
        hist: list[float] = []
        for i in idx:
            if np.isfinite(raw[i]):
                hist.append(float(raw[i]))
                hist = hist[-horizon:]
            if hist:
                out[i] = float(np.mean(hist))
        first = idx[np.isfinite(out[idx])]
        if len(first):
            out[idx[: np.searchsorted(idx, first[0])]] = out[first[0]]
    return out
