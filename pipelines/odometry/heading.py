"""Magnetometer hard-iron refinement from a solved trajectory: pure numpy/scipy, no gtsam.

A hard-iron calibration that is off by ``delta`` (tesla, body) turns into a heading error
that follows the robot's heading (about |delta_h| / |B_h| rad peak: 0.5-2.4 deg for the
simulator's 0.3 uT calibration error against a 22 uT horizontal field), and every VO step is
rotated by it: on a 10-minute surge log 2.4 deg became a cross-track drift of 2.5 % of the
distance. The graph cannot see it, since its yaw follows the magnetometer wherever the gyro
bias random walk lets it. The gyro can: through a turn it measures the heading change that
the magnetometer misreports. :func:`refine_hard_iron` solves that jointly, linearised about
a solution: per-keyframe world-yaw corrections ``eps`` (rad), yaw-rate bias corrections
``u`` (rad/s, world z), and ``delta``, from

- the magnetometer: ``m_k - R_k^T b = -eps_k R_k^T (e_z x b) + delta`` (``R_k`` body to
  world, ``b`` the earth field in the world frame, sigma ``mag_sigma_rad * |b|`` per axis,
  the graph's own weight);
- the gyro: ``eps_k - eps_{k-1} + u_{k-1} dt = 0`` with the gyro's noise density;
- the bias random walk on the total world-z bias, the solution's plus ``u``;
- a prior on ``delta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import splu

from pipelines.odometry.config import GraphConfig

__all__ = ["HardIronFit", "has_magnetometer", "refine_hard_iron"]

F64 = NDArray[np.float64]

#: fewer magnetometer keyframes than this: no refinement (nothing to fit)
MIN_MAG_ROWS = 50


@dataclass(frozen=True)
class HardIronFit:
    """The correction to subtract from the (already calibrated) body field, tesla."""

    delta_t: F64  # (3,) tesla, body
    sigma_t: F64  # (3,) 1-sigma of delta, tesla
    n_used: int  # magnetometer keyframes in the fit


def _mag_rows(mag: F64) -> NDArray[np.bool_]:
    m = np.asarray(mag, dtype=float)
    ok = np.all(np.isfinite(m), axis=1) & (np.linalg.norm(np.nan_to_num(m), axis=1) > 0)
    return np.asarray(ok, dtype=bool)


def has_magnetometer(mag: F64) -> bool:
    """At least :data:`MIN_MAG_ROWS` keyframes with a field: enough to refine the hard iron."""
    return int(_mag_rows(mag).sum()) >= MIN_MAG_ROWS


def refine_hard_iron(
    t: F64, r_wb: F64, gyro_bias: F64, mag: F64, b_world: F64, cfg: GraphConfig
) -> HardIronFit:
    """Joint least squares of the hard-iron correction and the yaw it has misled.

    ``t`` (n,) seconds, ``r_wb`` (n, 3, 3) solved body-to-world rotations, ``gyro_bias``
    (n, 3) solved gyro bias (rad/s, body), ``mag`` (n, 3) the body field the graph used
    (tesla, NaN rows: none). Raises ValueError without :func:`has_magnetometer` rows.
    """
    ok = _mag_rows(mag)
    n = len(t)
    if int(ok.sum()) < MIN_MAG_ROWS or n < 2:
        raise ValueError(f"{int(ok.sum())} magnetometer rows (< {MIN_MAG_ROWS}): nothing to fit")
    b = np.asarray(b_world, dtype=float)
    sig_m = cfg.mag_sigma_rad * float(np.linalg.norm(b))
    i_d = 2 * n  # columns: eps (n), u (n), delta (3)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    rhs: list[np.ndarray] = []
    n_eq = 0

    def block(c: list[np.ndarray], v: list[np.ndarray], y: F64, sigma: F64) -> None:
        """Equations sum_j v[j] x[c[j]] = y, one per row, each divided by its sigma."""
        nonlocal n_eq
        m = len(y)
        eq = n_eq + np.arange(m)
        for cj, vj in zip(c, v, strict=True):
            rows.append(eq)
            cols.append(np.asarray(cj, dtype=np.int64))
            vals.append(np.asarray(vj, dtype=float) / sigma)
        rhs.append(y / sigma)
        n_eq += m

    k = np.flatnonzero(ok)
    pred = np.einsum("nji,j->ni", r_wb[k], b)
    c = np.einsum("nji,j->ni", r_wb[k], np.cross([0.0, 0.0, 1.0], b))
    res = mag[k] - pred
    for a in range(3):
        block([k, np.full(len(k), i_d + a)], [-c[:, a], np.ones(len(k))], res[:, a],
              np.full(len(k), sig_m))  # fmt: skip
    dt = np.maximum(np.diff(t), 1e-6)
    j = np.arange(1, n)
    block([j, j - 1, n + j - 1], [np.ones(n - 1), -np.ones(n - 1), dt], np.zeros(n - 1),
          cfg.gyro_sigma * np.sqrt(dt))  # fmt: skip
    beta = np.einsum("nij,nj->ni", r_wb, gyro_bias)[:, 2]
    block([n + j, n + j - 1], [np.ones(n - 1), -np.ones(n - 1)], -np.diff(beta),
          cfg.gyro_bias_rw * np.sqrt(dt))  # fmt: skip
    block([np.array([n])], [np.ones(1)], np.zeros(1), np.array([cfg.prior_gyro_bias_sigma]))
    block([i_d + np.arange(3)], [np.ones(3)], np.zeros(3),
          np.full(3, cfg.hard_iron_prior_sigma_t))  # fmt: skip
    a_mat = sp.csr_matrix(
        (
            np.concatenate(vals),
            (np.concatenate(rows), np.concatenate(cols)),
        ),
        shape=(n_eq, 2 * n + 3),
    )
    y = np.concatenate(rhs)
    lu = splu((a_mat.T @ a_mat).tocsc())
    x = lu.solve(a_mat.T @ y)
    # delta's marginal sigma: the 3x3 block of the inverse normal matrix
    e = np.zeros((2 * n + 3, 3))
    e[i_d:, :] = np.eye(3)
    cov = lu.solve(e)[i_d:, :]
    return HardIronFit(np.asarray(x[i_d:], dtype=float),
                       np.sqrt(np.maximum(np.diag(np.atleast_2d(cov)), 0.0)), int(len(k)))  # fmt: skip
