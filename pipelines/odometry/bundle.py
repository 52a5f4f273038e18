"""Multi-view refinement of the VO's pairs: a bundle adjustment with the gyro's rotations held.

Two-view geometry leaves each pair's depths as noisy as its 8 px of parallax allows, and the
unit ratios that carry the sonar scale along a run (scale.py) rest on those depths. Here every
tracked pair k is re-solved inside a window of ``window`` consecutive keyframes of its linked
run (centred on it where the run allows): the tracks the window's pairs accepted (their RANSAC
inliers) are observed in every keyframe that saw them, so a point seen over four keyframes is
triangulated over three pairs' parallax.

With the rotations known (the gyro's, as the VO's), the projection constraint is linear in the
camera centres ``c_j`` and the points ``P_i`` (window frame = the first keyframe's camera):
``A(u_ij) Q_j^T (P_i - c_j) = 0`` with ``A(u) = [[1, 0, -x], [0, 1, -y]]``. A few rounds of
that linear solve (weighted by the last round's inverse depths and Cauchy weights) start
Gauss-Newton on the Cauchy-robust reprojection error in pixels: the reweighted linear solve
alone stops short of it (on synthetic windows it shrank the baselines, ratios 4 % off where
the reprojection fit is 0.3 % off). Every step eliminates the points (3x3 blocks) and solves
the centres in closed form with the gauge ``c_0 = 0`` and ``d . c_1 = 1`` (``d``: the first
pair's two-view direction).

Pair k then gets the window's points seen at keyframe k (in camera k, in units of its own
baseline ``|c_k - c_{k-1}| = 1``, as vo.py's) and the window's direction of its translation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from pipelines.odometry.scale import linked_runs, pair_ratio_stats
from pipelines.odometry.vo import VOKeyframes

__all__ = ["WindowSolution", "refine_keyframes", "solve_window"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class WindowSolution:
    """Centres ``c`` (W, 3) and points ``p`` (n, 3, NaN where seen once) in the window frame
    (the first keyframe's camera, units of ``d1 . c_1``), and ``inlier`` (n, W): where an
    observation holds after the robust fit."""

    c: F64
    p: F64
    inlier: NDArray[np.bool_]


def _reduced_camera_matrix(nij: F64, hinv: F64) -> F64:
    """Schur complement of the points in the normal matrix, over the centres (3W, 3W): the
    blocks ``nij`` (n, W, 3, 3) of each observation, ``hinv`` (n, 3, 3) the points' inverse
    blocks (a centre's Jacobian is the negative of its point's)."""
    n, w = nij.shape[:2]
    s = np.zeros((w, 3, w, 3))
    diag = nij.sum(axis=0)
    for j in range(w):
        s[j, :, j, :] = diag[j]
    t = np.matmul(nij, hinv[:, None]).transpose(1, 2, 0, 3).reshape(3 * w, 3 * n)
    u = nij.transpose(0, 2, 1, 3).reshape(3 * n, 3 * w)  # (n, c) x (l, d)
    out: F64 = s.reshape(3 * w, 3 * w) - t @ u
    return out


def _reprojection(
    q: F64, p: F64, c: F64, uv: F64, seen: NDArray[np.bool_], focal_px: float
) -> tuple[F64, NDArray[np.bool_], F64, F64]:
    """Predicted normalised coordinates (n, W, 2), where a seen point lies in front of its
    camera (n, W), its depth there (1 elsewhere) and the reprojection error in pixels
    (n, W, 2)."""
    # camera-frame points Q_j^T (P_i - c_j), (n, W, 3)
    x = np.matmul(p[:, None, None, :] - c[None, :, None, :], q[None])[..., 0, :]
    z = x[..., 2]
    front = seen & (z > 1e-9)
    zs = np.where(front, z, 1.0)
    pred = x[..., :2] / zs[..., None]
    return pred, front, zs, focal_px * (pred - uv)


def _a_rows(uv: F64) -> F64:
    """``A(u) = [[1, 0, -x], [0, 1, -y]]`` for normalised coordinates (..., 2) -> (..., 2, 3)."""
    a = np.zeros((*uv.shape[:-1], 2, 3))
    a[..., 0, 0] = a[..., 1, 1] = 1.0
    a[..., 0, 2], a[..., 1, 2] = -uv[..., 0], -uv[..., 1]
    return a


def solve_window(
    q: F64,
    uv: F64,
    seen: NDArray[np.bool_],
    d1: F64,
    focal_px: float,
    cauchy_px: float = 1.0,
    iterations: int = 5,
    max_error_px: float = 2.0,
    linear_rounds: int = 3,
    min_front: float = 0.9,
) -> WindowSolution | None:
    """Known-rotation bundle adjustment of one window.

    ``q`` (W, 3, 3): camera j -> window frame; ``uv`` (n, W, 2): normalised image coordinates
    of track i in camera j (anything where not ``seen``); ``seen`` (n, W); ``d1``: direction of
    ``c_1`` (the gauge ``d1 . c_1 = 1``). Started from the linear solution (``linear_rounds``,
    inverse-depth and Cauchy weighted), then Gauss-Newton on the Cauchy-robust reprojection
    error in pixels (``iterations``). Returns None where the centres are not determined. Observations more
    than ``max_error_px`` off at the end are not inliers; where fewer than ``min_front`` of the
    observations end in front of their cameras the window is degenerate (None).
    """
    n, w = seen.shape
    if w < 2 or n < 3:
        return None
    d1 = d1 / np.linalg.norm(d1)
    e1 = np.cross(d1, [1.0, 0.0, 0.0] if abs(d1[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d1, e1)
    # c = B theta + o: c_0 = 0, c_1 = d1 + e1 t0 + e2 t1, c_j (j >= 2) free
    b = np.zeros((3 * w, 2 + 3 * (w - 2)))
    b[3:6, 0], b[3:6, 1] = e1, e2
    b[6:, 2:] = np.eye(3 * (w - 2))
    o = np.zeros(3 * w)
    o[3:6] = d1
    ok_pt = seen.sum(axis=1) >= 2
    if ok_pt.sum() < 3:
        return None
    uv, seen = uv[ok_pt], seen[ok_pt]
    eye = 1e-12 * np.eye(3)
    # linear start: A(u) Q_j^T (P_i - c_j) = 0, weighted by the inverse depth
    m = np.matmul(_a_rows(uv), q.transpose(0, 2, 1)[None])
    mm = np.matmul(m.swapaxes(-1, -2), m)
    wt = seen.astype(float)
    for _ in range(linear_rounds):
        nij = mm * (wt**2)[..., None, None]
        hinv = np.linalg.inv(nij.sum(axis=1) + eye)
        s2 = _reduced_camera_matrix(nij, hinv)
        lhs = b.T @ s2 @ b
        if np.linalg.cond(lhs) > 1e12:
            return None
        c = (b @ (-np.linalg.solve(lhs, b.T @ s2 @ o)) + o).reshape(w, 3)
        p = np.matmul(hinv, np.matmul(nij, c[None, :, :, None]).sum(axis=1))[..., 0]
        _, front, zs, r = _reprojection(q, p, c, uv, seen, focal_px)
        err = np.linalg.norm(r, axis=-1)
        wt = np.where(front, 1.0 / (zs * np.sqrt(1.0 + (err / cauchy_px) ** 2)), 0.0)
    # Gauss-Newton on the reprojection error; the gauge holds (dc_0 = 0, d1 . dc_1 = 0)
    for _ in range(iterations):
        pred, front, zs, r = _reprojection(q, p, c, uv, seen, focal_px)
        err = np.linalg.norm(r, axis=-1)
        rob = np.where(front, 1.0 / np.sqrt(1.0 + (err / cauchy_px) ** 2), 0.0)
        # d r / d P (n, W, 2, 3), Cauchy-weighted; d r / d c_j is its negative
        jp = np.matmul(_a_rows(pred), q.transpose(0, 2, 1)[None])
        jp *= (focal_px * rob / zs)[..., None, None]
        rw = r * rob[..., None]
        nij = np.matmul(jp.swapaxes(-1, -2), jp)
        hinv = np.linalg.inv(nij.sum(axis=1) + 1e-9 * np.eye(3))
        jr = np.matmul(jp.swapaxes(-1, -2), rw[..., None])[..., 0]  # (n, W, 3)
        gi, hj = jr.sum(axis=1), jr.sum(axis=0)
        s2 = _reduced_camera_matrix(nij, hinv)
        hg = np.matmul(hinv, gi[..., None])  # (n, 3, 1)
        rhs = (hj - np.matmul(nij, hg[:, None]).sum(axis=0)[..., 0]).ravel()
        lhs = b.T @ s2 @ b
        if np.linalg.cond(lhs) > 1e12:
            return None
        dc = (b @ np.linalg.solve(lhs, b.T @ rhs)).reshape(w, 3)
        back = np.matmul(nij, dc[None, :, :, None]).sum(axis=1) - gi[..., None]
        c, p = c + dc, p + np.matmul(hinv, back)[..., 0]
    _, front, _, r = _reprojection(q, p, c, uv, seen, focal_px)
    if front.sum() < min_front * seen.sum():
        return None  # points behind the cameras: a degenerate window (no parallax)
    inlier = np.zeros((n, w), bool)
    inlier[ok_pt] = front & (np.linalg.norm(r, axis=-1) <= max_error_px)
    p_all = np.full((n, 3), np.nan)
    p_all[ok_pt] = p
    return WindowSolution(c, p_all, inlier)


def refine_keyframes(
    kf: VOKeyframes,
    k_mat: F64,
    window: int = 5,
    cauchy_px: float = 1.0,
    max_error_px: float = 2.0,
    min_points: int = 10,
    min_shared: int = 10,
) -> VOKeyframes:
    """``kf`` with each tracked pair's points and translation direction from a window of
    ``window`` keyframes of its run (runs of one pair, or keyframes without observations,
    keep their two-view solution). Rotations, flags and counts are unchanged; ``ratio_sigma``
    holds the two-view unit ratios' standard errors (scale.pair_ratio_stats over at least
    ``min_shared`` shared tracks): the refined points of neighbouring pairs come from
    overlapping windows, so their scatter understates how far the ratios may be off (on a
    surge log the smoothing trusted the refined ratios too far: 15 more keyframes missed)."""
    if window < 3 or not kf.obs_ids or len(kf.obs_ids) != len(kf):
        return kf
    kinv = np.asarray(np.linalg.inv(k_mat), dtype=float)
    focal = float(k_mat[0, 0])
    points, point_ids = list(kf.points), list(kf.point_ids)
    t_cam = kf.t_cam.copy()
    for first, end in linked_runs(np.where(kf.tracked, 0.0, np.nan)):  # keyframes first..end-1
        last = end - 1
        if last - first + 1 < 3:
            continue
        wlen = min(window, last - first + 1)
        for k in range(first + 1, last + 1):
            lo = int(np.clip(k - 1 - (wlen - 2) // 2, first, last - wlen + 1))
            sol_pts = _refine_pair(kf, kinv, focal, lo, lo + wlen - 1, k, cauchy_px,
                                   max_error_px, min_points)  # fmt: skip
            if sol_pts is not None:
                points[k], point_ids[k], t_cam[k] = sol_pts
    _, sig = pair_ratio_stats(kf.points, kf.point_ids, kf.tracked, kf.r_cam, kf.t_cam, min_shared)
    return replace(kf, t_cam=t_cam, points=points, point_ids=point_ids, ratio_sigma=sig)


def _refine_pair(
    kf: VOKeyframes,
    kinv: F64,
    focal: float,
    lo: int,
    hi: int,
    k: int,
    cauchy_px: float,
    max_error_px: float,
    min_points: int,
) -> tuple[F64, I64, F64] | None:
    """Pair k's points (camera k, its baseline's units), ids and unit direction from the
    window of keyframes lo..hi, or None where the window does not solve."""
    w = hi - lo + 1
    # the tracks the window's pairs accepted
    ids = np.unique(np.concatenate([kf.point_ids[j] for j in range(lo + 1, hi + 1)]))
    if len(ids) < min_points:
        return None
    uv = np.zeros((len(ids), w, 2))
    seen = np.zeros((len(ids), w), bool)
    for j in range(w):
        oid, opx = kf.obs_ids[lo + j], kf.obs_px[lo + j]
        _, ia, ib = np.intersect1d(ids, oid, assume_unique=True, return_indices=True)
        hom = np.c_[opx[ib], np.ones(len(ib))] @ kinv.T
        uv[ia, j] = hom[:, :2] / hom[:, 2:3]
        seen[ia, j] = True
    q = np.empty((w, 3, 3))
    q[0] = np.eye(3)
    for j in range(1, w):
        q[j] = q[j - 1] @ kf.r_cam[lo + j]
    sol = solve_window(q, uv, seen, kf.t_cam[lo + 1], focal, cauchy_px, max_error_px=max_error_px)
    if sol is None:
        return None
    j1, j0 = k - lo, k - 1 - lo
    base_w = sol.c[j1] - sol.c[j0]
    b = float(np.linalg.norm(base_w))
    if not np.isfinite(b) or b <= 0:
        return None
    use = sol.inlier[:, j1] & (sol.inlier.sum(axis=1) >= 2)
    if use.sum() < min_points:
        return None
    x = (sol.p[use] - sol.c[j1]) @ q[j1]  # Q_k^T (P - c_k), row-wise
    t_dir = q[j0].T @ base_w / b
    return np.asarray(x / b, float), np.asarray(ids[use], np.int64), t_dir
