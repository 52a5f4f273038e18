"""Pure helpers between sensor arrays and the graph: resampling, hard iron, dead reckoning."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from pipelines.odometry.geometry import triad

__all__ = [
    "interp_rows",
    "hard_iron_circle_fit",
    "gyro_rotation",
    "dead_reckoning",
    "interpolate_states",
]

F64 = NDArray[np.float64]


def interp_rows(t_query: F64, t: F64, x: F64, max_gap_s: float = 0.5) -> F64:
    """Linear interpolation of rows of ``x`` (n, d) at ``t_query``; NaN farther than max_gap_s."""
    x2 = np.asarray(x, dtype=float).reshape(len(t), -1)
    out = np.full((len(t_query), x2.shape[1]), np.nan)
    if len(t) == 0:
        return out
    for j in range(x2.shape[1]):
        out[:, j] = np.interp(t_query, t, x2[:, j])
    i = np.clip(np.searchsorted(t, t_query), 1, max(len(t) - 1, 1))
    near = np.minimum(np.abs(t_query - t[i - 1]), np.abs(t_query - t[np.minimum(i, len(t) - 1)]))
    out[near > max_gap_s] = np.nan
    return out


def hard_iron_circle_fit(mag: F64, b_world: F64) -> tuple[F64, float]:
    """Hard-iron offset (tesla, body) from a swim that turns: circle fit of (mx, my).

    The robot swims nearly level, so (mx, my) trace a circle around (hx, hy); hz is the mean
    mz minus the field's vertical component. Returns (offset, heading coverage in rad).
    """
    m = np.asarray(mag, dtype=float)
    a = np.c_[2 * m[:, 0], 2 * m[:, 1], np.ones(len(m))]
    sol, *_ = np.linalg.lstsq(a, (m[:, :2] ** 2).sum(1), rcond=None)
    hx, hy = sol[0], sol[1]
    ang = np.unwrap(np.arctan2(m[:, 1] - hy, m[:, 0] - hx))
    return np.array([hx, hy, float(np.mean(m[:, 2])) - b_world[2]]), float(np.ptp(ang))


def gyro_rotation(imu_t: F64, gyro: F64, t0: float, t1: float, jumps: F64 | None = None) -> F64:
    """Body rotation R_{b0 b1} from integrating the gyro over [t0, t1] (times in s), the rate
    linear between samples (trapezoid rule; holding each sample until the next lags a turn by
    half a sample: p95 error of the keyframe rotations 0.04-0.06 deg vs 0.09-0.11 on simulator
    logs). ``jumps``: sorted times (s) where the rate may jump (commands that changed): in a
    sample interval [t_i, t_i+1) holding one, the rate is sample i's up to the jump and sample
    i+1's after it, where the trapezoid would spread the jump over the interval; a sample on a
    jump's time reads the rate before it (the simulator's gyro does). A rate that does not jump
    loses nothing: its two samples agree."""
    i = max(int(np.searchsorted(imu_t, t0, side="right")) - 1, 0)
    j = min(int(np.searchsorted(imu_t, t1, side="left")), len(imu_t) - 1)
    knots = [np.array([t0, t1]), imu_t[i + 1 : j]]
    if jumps is not None and len(jumps):
        knots.append(jumps[(jumps > t0) & (jumps < t1)])
    ts = np.unique(np.clip(np.concatenate(knots), t0, t1))
    if len(imu_t) < 2 or len(ts) < 2:
        steps = np.broadcast_to(gyro[i], (max(len(ts) - 1, 0), 3)) * np.diff(ts)[:, None]
    else:
        w = np.stack([np.interp(ts, imu_t, gyro[:, c]) for c in range(3)], axis=1)
        rate = 0.5 * (w[1:] + w[:-1])
        if jumps is not None and len(jumps):
            mid = 0.5 * (ts[1:] + ts[:-1])
            k = np.clip(np.searchsorted(imu_t, mid, side="right") - 1, 0, len(imu_t) - 2)
            lo, hi = imu_t[k], imu_t[k + 1]
            q = np.searchsorted(jumps, lo, side="left")  # a jump at a sample: that sample
            c = jumps[np.minimum(q, len(jumps) - 1)]  # is the rate before it (left limit)
            held = (q < len(jumps)) & (c < hi) & (mid > lo) & (mid < hi)
            side = np.where((mid < c)[:, None], gyro[k], gyro[k + 1])
            rate = np.where(held[:, None], side, rate)
        steps = rate * np.diff(ts)[:, None]
    rot = Rotation.identity()
    for step in steps:
        rot = rot * Rotation.from_rotvec(step)
    return np.asarray(rot.as_matrix())


def dead_reckoning(
    t: F64, accel: F64, mag: F64, depth: F64, b_world: F64, thrust: float
) -> tuple[F64, F64, F64]:
    """Attitude (TRIAD of accelerometer and magnetometer), the speed prior along the nose,
    depth for z. Horizontal origin at the first keyframe. Returns (r, p, v)."""
    r = triad(accel, mag, b_world)
    v = r @ np.array([thrust, 0.0, 0.0])
    p = np.zeros((len(t), 3))
    dt = np.diff(t)
    p[1:, :2] = np.cumsum(v[:-1, :2] * dt[:, None], axis=0)
    z = -np.asarray(depth, dtype=float)
    ok = np.isfinite(z)
    p[:, 2] = np.interp(t, t[ok], z[ok]) if ok.any() else 0.0
    return r, p, v


def interpolate_states(
    tq: F64, t: F64, p: F64, v: F64, r: F64, sigma: F64
) -> tuple[F64, F64, F64, F64, NDArray[np.int64]]:
    """Poses at ``tq`` from keyframe states: cubic Hermite position (with velocities), slerp
    attitude, linear velocity and sigma. Returns (p, v, quat wxyz, sigma, segment index k)."""
    tq = np.clip(tq, t[0], t[-1])
    k = np.clip(np.searchsorted(t, tq, side="right"), 1, len(t) - 1)
    t0, t1 = t[k - 1], t[k]
    h = np.maximum(t1 - t0, 1e-9)
    s = ((tq - t0) / h)[:, None]
    h00, h10, h01, h11 = (
        2 * s**3 - 3 * s**2 + 1,
        s**3 - 2 * s**2 + s,
        -2 * s**3 + 3 * s**2,
        s**3 - s**2,
    )
    pq = h00 * p[k - 1] + h10 * h[:, None] * v[k - 1] + h01 * p[k] + h11 * h[:, None] * v[k]
    vq = (1 - s) * v[k - 1] + s * v[k]
    sq = (1 - s) * sigma[k - 1] + s * sigma[k]
    rq = Slerp(t, Rotation.from_matrix(r))(tq).as_quat()  # xyzw
    q = np.c_[rq[:, 3], rq[:, :3]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return pq, vq, q, sq, k
