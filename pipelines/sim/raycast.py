"""Ray casting against the heightfield (vectorised numpy).

Each ray advances by the largest of three conservative steps: its clearance over the terrain
divided by its fastest possible closing rate (a per-block slope bound), its descent to the
block's maximum height (both valid while it moves at most one block horizontally), and, above
the maximum height of a coarse block, a move of one coarse block. A floor on the step that grows
with distance keeps grazing rays cheap; a ray that ends up under the terrain is refined by
bisection and a final secant step.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["HeightField", "cast_rays", "cast_rays_steep"]


class HeightField(Protocol):
    z_max: float
    block_m: float

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...

    def block_bounds(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def coarse_zmax(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...

    def height_and_slope(
        self, x: np.ndarray, y: np.ndarray, ux: np.ndarray, uy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


# rows of the per-ray state matrix
_T, _TP, _DX, _DY, _DZ, _DXY, _CAP, _INV, _ID = range(9)


def cast_rays(
    hf: HeightField,
    origin: np.ndarray,
    dirs: np.ndarray,
    t_max: float,
    *,
    min_step: float = 0.03,
    step_growth: float = 0.015,
    refine: int = 4,
    relax: float = 1.6,
    max_iter: int = 400,
) -> np.ndarray:
    """Distance (m) along unit rays ``origin + t * dirs`` (world frame, shape (N, 3)) to the
    first terrain hit, ``inf`` for rays that reach ``t_max`` or leave upward.

    ``relax`` > 1 over-relaxes the slope step (a step may then skip a feature thinner than
    the step, never a hill: the bracket still holds a surface crossing)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d_all = np.asarray(dirs, dtype=np.float64)
    n = d_all.shape[0]
    out = np.full(n, np.inf)
    z_top = hf.z_max + 1e-3
    dz_all = d_all[:, 2]
    if o[2] > z_top:  # start at the plane of the highest terrain
        idx = np.flatnonzero(dz_all < -1e-9)
        t0 = (o[2] - z_top) / -dz_all[idx]
    else:
        idx = np.arange(n)
        t0 = np.zeros(n)
    S = np.empty((9, idx.size))
    S[_T] = t0
    S[_TP] = t0
    S[_DX : _DZ + 1] = d_all[idx].T
    S[_DXY] = np.hypot(S[_DX], S[_DY])
    S[_CAP] = hf.block_m / np.maximum(S[_DXY], 1e-9)  # at most one block horizontally
    S[_INV] = 1.0 / np.maximum(-S[_DZ], 1e-9)
    S[_ID] = idx
    coarse = 8.0 * hf.block_m
    lo_all: list[np.ndarray] = []
    for _ in range(max_iter):
        if S.shape[1] == 0:
            break
        t, dz = S[_T], S[_DZ]
        px = o[0] + t * S[_DX]
        py = o[1] + t * S[_DY]
        pz = o[2] + t * dz
        gap = pz - hf.height(px, py)
        hit = gap <= 0.0
        gone = hit | (t >= t_max) | ((dz >= 0) & (pz > z_top))
        if gone.any():
            if hit.any():
                lo_all.append(S[[_TP, _T, _ID]][:, hit])
            keep = ~gone
            S = S[:, keep]
            t, dz, gap, px, py, pz = S[_T], S[_DZ], gap[keep], px[keep], py[keep], pz[keep]
        slope, zmax = hf.block_bounds(px, py)
        closing = slope * S[_DXY] - dz
        cap = S[_CAP]
        step = np.where(closing > 1e-9, gap * relax / np.maximum(closing, 1e-9), cap)
        above = pz - zmax
        step = np.maximum(step, np.where(above > 0, np.where(dz < 0, above * S[_INV], cap), 0))
        np.minimum(step, cap, out=step)
        # far above a coarse block's terrain: move a whole coarse block
        far = pz > hf.coarse_zmax(px, py)
        if far.any():
            big = coarse / np.maximum(S[_DXY], 1e-9)
            if (dz < 0).any():
                big = np.minimum(big, np.where(dz < 0, (pz - zmax) * S[_INV], big))
            step = np.where(far, np.maximum(step, big), step)
        S[_TP] = t
        S[_T] = np.minimum(t + np.maximum(step, min_step + step_growth * t), t_max)
    if not lo_all:
        return out
    B = np.concatenate(lo_all, axis=1)
    lo, hi, ids = B[0], B[1], B[2].astype(np.int64)
    dx, dy, dz = d_all[ids].T

    def gap_at(tt: np.ndarray) -> np.ndarray:
        g: np.ndarray = o[2] + tt * dz - hf.height(o[0] + tt * dx, o[1] + tt * dy)
        return g

    g_lo = gap_at(lo)
    g_hi = gap_at(hi)
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        g = gap_at(mid)
        up = g > 0
        lo = np.where(up, mid, lo)
        g_lo = np.where(up, g, g_lo)
        hi = np.where(up, hi, mid)
        g_hi = np.where(up, g_hi, g)
    denom = g_lo - g_hi
    frac = np.where(denom > 1e-12, g_lo / np.maximum(denom, 1e-12), 0.5)
    out[ids] = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
    return out


def cast_rays_steep(
    hf: HeightField,
    origin: np.ndarray,
    dirs: np.ndarray,
    t_max: float,
    *,
    conservative: int = 3,
    newton: int = 4,
    tol: float = 2e-3,
) -> np.ndarray:
    """Distance along steep, downward unit rays (the down camera, the sonar) to the terrain.

    A few conservative steps (as :func:`cast_rays`, on every ray at once) bring each ray close
    to the surface from above, then Newton steps on the clearance (with the terrain's slope
    along the ray) converge on the crossing; rays that do not converge within ``tol`` metres
    are finished by :func:`cast_rays`. Rays going up or past ``t_max`` are ``inf``."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(dirs, dtype=np.float64)
    dx, dy, dz = d[:, 0].copy(), d[:, 1].copy(), d[:, 2].copy()
    down = np.maximum(-dz, 1e-6)
    dxy = np.hypot(dx, dy)
    cap = hf.block_m / np.maximum(dxy, 1e-9)
    z_top = float(hf.coarse_zmax(np.array([o[0]]), np.array([o[1]]))[0])
    t = np.full(d.shape[0], max(0.0, o[2] - z_top)) / down
    for _ in range(conservative):
        px, py = o[0] + t * dx, o[1] + t * dy
        gap = np.maximum(o[2] + t * dz - hf.height(px, py), 0.0)
        slope, _z = hf.block_bounds(px, py)
        t = t + np.minimum(gap / (slope * dxy + down), cap)
    for _ in range(newton):
        h, slope_along = hf.height_and_slope(o[0] + t * dx, o[1] + t * dy, dx, dy)
        gap = o[2] + t * dz - h
        t = t + gap / np.maximum(down + slope_along, 0.3 * down)
    h = hf.height(o[0] + t * dx, o[1] + t * dy)
    ok = (np.abs(o[2] + t * dz - h) < tol) & (dz < 0) & (t >= 0)
    out = np.where(ok, t, np.inf)
    redo = np.flatnonzero(~ok & (dz < 0))
    if redo.size:
        out[redo] = cast_rays(hf, o, d[redo], t_max, relax=1.0)
    out[(dz >= 0) | (out > t_max)] = np.inf
    return out
