"""Ray casting against the heightfield (vectorised numpy).

- :func:`cast_rays_fan` (the front camera): the terrain is sampled once on vertical half-planes
  through the camera centre, finer than the pixels; a running maximum of each plane's
  elevation slope gives every ray its first crossing by one binary search, then the crossing
  is checked and refined on the ray itself (rays that pass beside what the planes saw march on
  along themselves).
- :func:`cast_rays_steep` (the down camera, the sonar): conservative steps, then Newton steps.
- :func:`cast_rays` (any rays): each ray advances by the largest of three conservative steps:
  its clearance over the terrain divided by its fastest possible closing rate (a per-block
  slope bound), its descent to the block's maximum height (both valid while it moves at most
  one block horizontally), and, above the maximum height of a coarse block, a move of one
  coarse block. A floor on the step that grows with distance keeps grazing rays cheap; a ray
  that ends up under the terrain is refined by bisection and a final secant step.
- :func:`cast_rays_reference`: every ray at 5 mm to 5 cm steps; slow, for tests.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

__all__ = [
    "HeightField",
    "cast_rays",
    "cast_rays_fan",
    "cast_rays_reference",
    "cast_rays_steep",
    "radial_samples",
]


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
    march_step: float = 0.01,
) -> np.ndarray:
    """Distance along steep, downward unit rays (the down camera, the sonar) to the terrain.

    A few conservative steps (as :func:`cast_rays`, on every ray at once) bring each ray close
    to the surface from above, then Newton steps on the clearance (with the terrain's slope
    along the ray) converge on the crossing; rays that do not converge within ``tol`` metres
    are marched on from where the conservative steps left them, at steps of
    ``march_step + 0.01 t`` (m), and bisected. Rays going up or past ``t_max`` are ``inf``."""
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
    t_free = t.copy()  # every ray is above the terrain up to here
    for _ in range(newton):
        h, slope_along = hf.height_and_slope(o[0] + t * dx, o[1] + t * dy, dx, dy)
        gap = o[2] + t * dz - h
        t = t + gap / np.maximum(down + slope_along, 0.3 * down)
    h = hf.height(o[0] + t * dx, o[1] + t * dy)
    ok = (np.abs(o[2] + t * dz - h) < tol) & (dz < 0) & (t >= 0)
    out = np.where(ok, t, np.inf)
    redo = np.flatnonzero(~ok & (dz < 0))
    if redo.size:
        out[redo] = _march_and_refine(hf, o, d[redo], t_free[redo], march_step, 0.01, t_max, 24)
    out[(dz >= 0) | (out > t_max)] = np.inf
    return out


def radial_samples(r_max: float, dr0: float, growth: float) -> np.ndarray:
    """Sample distances ``r_j = (dr0 / growth) * ((1 + growth)^j - 1)``, j = 1.., up to the
    first one at or past ``r_max``: spacing ``dr0 + growth * r`` (m)."""
    k = max(1, math.ceil(math.log1p(max(r_max, 0.0) * growth / dr0) / math.log1p(growth)))
    out: np.ndarray = (dr0 / growth) * np.expm1(np.arange(1, k + 2) * math.log1p(growth))
    n = int(np.searchsorted(out, r_max, side="left")) + 1  # guard against rounding in k
    return out[: min(n, out.size)]


def _squash(s: np.ndarray) -> np.ndarray:
    """A monotone map of slopes onto (-1, 1)."""
    out: np.ndarray = s / (1.0 + np.abs(s))
    return out


def cast_rays_fan(
    hf: HeightField,
    origin: np.ndarray,
    dirs: np.ndarray,
    t_max: float,
    *,
    pixel_angle: float,
    bin_pixels: float = 0.5,
    dr0: float = 0.04,
    growth: float = 0.012,
    refine: int = 4,
    chunk: int = 12,
) -> np.ndarray:
    """Distance (m) along unit rays ``origin + t * dirs`` (world frame, (N, 3)) to the first
    terrain hit, ``inf`` beyond ``t_max``: for a camera's rays from one centre (a fan).

    The terrain is sampled once on vertical half-planes through the centre, one every
    ``bin_pixels * pixel_angle`` of azimuth, at horizontal distances spaced ``dr0 + growth * r``
    (m); the running maximum of each plane's elevation slope ``(h(r) - z0) / r`` tells, by one
    binary search per ray, the first sample where a ray of slope ``dz / |dxy|`` meets the
    terrain of either plane beside it (the planes bracket the ray within a quarter pixel). The
    crossing is then found on the ray itself: checked at both ends of that sample interval,
    bisected ``refine`` times and finished by a secant step. A ray found still above the
    terrain at the end of its interval (it passes beside what the planes saw) is marched on
    along itself at the same sample spacing, ``chunk`` samples at a time. Fans wider than
    about 160 degrees of azimuth (a camera looking straight down or up) use :func:`cast_rays`."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(dirs, dtype=np.float64)
    n = d.shape[0]
    out = np.full(n, np.inf)
    if n == 0:
        return out
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    dxy = np.hypot(dx, dy)
    mx, my = float(dx.sum()), float(dy.sum())
    mn = math.hypot(mx, my)
    if mn < 1e-6 * n:
        return cast_rays(hf, o, d, t_max)
    mx, my = mx / mn, my / mn
    phi = np.arctan2(mx * dy - my * dx, mx * dx + my * dy)  # azimuth from the mean direction
    step = bin_pixels * pixel_angle
    p0 = float(phi.min()) - step
    if float(phi.max()) - p0 > math.radians(160.0):
        return cast_rays(hf, o, d, t_max)
    if o[2] <= float(hf.height(o[:1], o[1:2])[0]):  # the centre is inside the terrain
        return np.zeros(n)
    nb = int(math.ceil((float(phi.max()) - p0) / step)) + 2
    ang = p0 + step * np.arange(nb)
    ca = mx * np.cos(ang) - my * np.sin(ang)
    sa = my * np.cos(ang) + mx * np.sin(ang)
    r = radial_samples(t_max * float(dxy.max()), dr0, growth)
    K = r.size
    H = hf.height(o[0] + ca[:, None] * r, o[1] + sa[:, None] * r)
    S = _squash((H - o[2]) / r)
    np.maximum.accumulate(S, axis=1, out=S)
    env = np.maximum(S[:-1], S[1:])  # the two planes either side of a ray
    env += 3.0 * np.arange(nb - 1)[:, None]  # rows in increasing order: one global search
    k = ((phi - p0) / step).astype(np.int64)
    np.clip(k, 0, nb - 2, out=k)
    inv_all = 1.0 / np.maximum(dxy, 1e-12)
    q = _squash(dz * inv_all) + 3.0 * k
    j = np.searchsorted(env.ravel(), q, side="left") - k * K
    cand = np.flatnonzero(j < K)
    if cand.size == 0:
        return out
    jc = j[cand]
    rr = np.concatenate([[0.0], r])
    inv = inv_all[cand]
    lo = rr[jc] * inv
    hi = np.minimum(rr[jc + 1] * inv, t_max)
    cx, cy, cz = dx[cand], dy[cand], dz[cand]

    def gap(tt: np.ndarray) -> np.ndarray:
        g: np.ndarray = o[2] + tt * cz - hf.height(o[0] + tt * cx, o[1] + tt * cy)
        return g

    g_lo = gap(lo)
    g_hi = gap(hi)
    ok = (g_lo > 0) & (g_hi <= 0) & (lo < t_max)
    bad = np.flatnonzero(~ok)
    if bad.size:  # march those rays along themselves, from where they are known free
        t0 = np.where(g_lo[bad] > 0, hi[bad], 0.0)
        cb = cand[bad]
        lo_b, hi_b, glo_b, ghi_b, found = _march(
            hf, o, d[cb], t0, dr0 * inv_all[cb], growth, t_max, chunk
        )
        lo[bad], hi[bad], g_lo[bad], g_hi[bad] = lo_b, hi_b, glo_b, ghi_b
        ok[bad] = found
    sel = np.flatnonzero(ok)
    out[cand[sel]] = _bisect(hf, o, d[cand[sel]], lo[sel], hi[sel], g_lo[sel], g_hi[sel], refine)
    return out


def _march(
    hf: HeightField,
    o: np.ndarray,
    d: np.ndarray,
    t0: np.ndarray,
    dt0: np.ndarray | float,
    growth: float,
    t_max: float,
    chunk: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """March rays along themselves from ``t0`` (where each is above the terrain) at steps of
    ``dt0 + growth * t`` (m), ``chunk`` samples per round: the first interval ``(lo, hi)`` (m
    along the ray) that ends under the terrain, the gaps at both ends, and whether one was
    found before ``t_max``."""
    m = d.shape[0]
    c = np.broadcast_to(np.asarray(dt0, dtype=np.float64) / growth, (m,))
    scale = (1.0 + growth) ** np.arange(1, chunk + 1)
    lo = np.asarray(t0, dtype=np.float64).copy()
    g_lo = o[2] + lo * d[:, 2] - hf.height(o[0] + lo * d[:, 0], o[1] + lo * d[:, 1])
    hi = lo.copy()
    g_hi = g_lo.copy()
    found = np.zeros(m, dtype=bool)
    act = np.arange(m)
    t_prev, g_prev = lo.copy(), g_lo.copy()
    while act.size:
        ca = c[act, None]
        tt = np.minimum((t_prev[act, None] + ca) * scale - ca, t_max)
        da = d[act]
        g = o[2] + tt * da[:, 2:3] - hf.height(o[0] + tt * da[:, 0:1], o[1] + tt * da[:, 1:2])
        under = g <= 0
        has = under.any(axis=1)
        first = under.argmax(axis=1)
        hit = np.flatnonzero(has)
        a_hit, f = act[hit], first[hit]
        fm = np.maximum(f - 1, 0)
        lo[a_hit] = np.where(f > 0, tt[hit, fm], t_prev[a_hit])
        g_lo[a_hit] = np.where(f > 0, g[hit, fm], g_prev[a_hit])
        hi[a_hit] = tt[hit, f]
        g_hi[a_hit] = g[hit, f]
        found[a_hit] = True
        cont = ~has & (tt[:, -1] < t_max)
        act = act[cont]
        t_prev[act] = tt[cont, -1]
        g_prev[act] = g[cont, -1]
    return lo, hi, g_lo, g_hi, found


def _bisect(
    hf: HeightField,
    o: np.ndarray,
    d: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    g_lo: np.ndarray,
    g_hi: np.ndarray,
    refine: int,
) -> np.ndarray:
    """The crossing inside brackets ``(lo, hi)`` (above, under the terrain): ``refine``
    bisections, then a secant step (m along the rays)."""
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        g = o[2] + mid * d[:, 2] - hf.height(o[0] + mid * d[:, 0], o[1] + mid * d[:, 1])
        up = g > 0
        lo = np.where(up, mid, lo)
        g_lo = np.where(up, g, g_lo)
        hi = np.where(up, hi, mid)
        g_hi = np.where(up, g_hi, g)
    denom = g_lo - g_hi
    frac = np.where(denom > 1e-12, g_lo / np.maximum(denom, 1e-12), 0.5)
    out: np.ndarray = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
    return out


def _march_and_refine(
    hf: HeightField,
    o: np.ndarray,
    d: np.ndarray,
    t0: np.ndarray,
    dt0: np.ndarray | float,
    growth: float,
    t_max: float,
    chunk: int = 12,
    refine: int = 4,
) -> np.ndarray:
    """:func:`_march` then :func:`_bisect`: distances to the first crossing, ``inf`` if none."""
    lo, hi, g_lo, g_hi, found = _march(hf, o, d, t0, dt0, growth, t_max, chunk)
    out = np.full(d.shape[0], np.inf)
    f = np.flatnonzero(found)
    out[f] = _bisect(hf, o, d[f], lo[f], hi[f], g_lo[f], g_hi[f], refine)
    return out


def cast_rays_reference(
    hf: HeightField,
    origin: np.ndarray,
    dirs: np.ndarray,
    t_max: float,
    *,
    step0: float = 0.005,
    growth: float = 0.002,
    chunk: int = 1024,
) -> np.ndarray:
    """Slow reference: every ray sampled at steps of ``step0 + growth * t`` (5 mm near, 5 cm at
    20 m), the first crossing bisected to 0.1 mm; ``inf`` beyond ``t_max``. For tests."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(dirs, dtype=np.float64)
    ts = np.concatenate([[0.0], np.minimum(radial_samples(t_max, step0, growth), t_max)])
    out = np.full(d.shape[0], np.inf)
    for s in range(0, d.shape[0], chunk):
        dd = d[s : s + chunk]
        p = o + ts[None, :, None] * dd[:, None, :]
        under = p[..., 2] - hf.height(p[..., 0], p[..., 1]) <= 0
        has = under.any(axis=1)
        j = under.argmax(axis=1)
        out[s + np.flatnonzero(has & (j == 0))] = 0.0
        idx = np.flatnonzero(has & (j > 0))
        lo, hi = ts[j[idx] - 1], ts[j[idx]]
        di = dd[idx]
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            q = o + mid[:, None] * di
            up = q[:, 2] - hf.height(q[:, 0], q[:, 1]) > 0
            lo = np.where(up, mid, lo)
            hi = np.where(up, hi, mid)
        out[s + idx] = 0.5 * (lo + hi)
    return out
