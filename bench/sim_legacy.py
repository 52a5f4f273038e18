"""The simulator's ray casting and rendering as they were before the fan caster (commit
a7a2203 of pipelines/sim/raycast.py and render.py, frozen), so that bench_sim.py can time the
old and the new code side by side in one run. Not used by the pipeline."""

# ruff: noqa

from __future__ import annotations

from typing import Protocol

import numpy as np

from pipelines.sim.camera import PinholeCamera
from pipelines.sim.render import Render
from pipelines.sim.world import ATTR_CORAL, ATTR_HUE, ATTR_ROCK, ATTR_SHADE, World

__all__ = ["cast_rays", "cast_rays_steep", "render"]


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


_ATTEN_BGR = np.array([0.55, 0.8, 2.0], dtype=np.float32)  # red fades first
_SAND = np.array([0.60, 0.74, 0.80], dtype=np.float32)
_ROCK = np.array([0.40, 0.43, 0.46], dtype=np.float32)
_PALETTE = np.array(
    [
        [0.55, 0.22, 0.60],  # purple
        [0.15, 0.45, 0.90],  # orange
        [0.30, 0.60, 0.45],  # olive green
        [0.20, 0.30, 0.55],  # brown
        [0.60, 0.45, 0.90],  # pink
        [0.55, 0.22, 0.60],
    ],
    dtype=np.float32,
)


_NOISE_BANK = np.random.default_rng(0x1A6E).standard_normal(1 << 20).astype(np.float32)


def _pixel_noise(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` unit Gaussian samples: a slice of a fixed bank at a seeded random offset (cheap;
    successive frames get independent-looking noise)."""
    start = int(rng.integers(0, _NOISE_BANK.size - n))
    out: np.ndarray = _NOISE_BANK[start : start + n]
    return out


def _lod(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """Octave weight: 1 when the wavelength spans >= 4 pixels, 0 at <= 2 pixels."""
    w: np.ndarray = np.clip(wavelength / (2.0 * footprint) - 1.0, 0.0, 1.0)
    return w


def _octaves(
    world: World, x: np.ndarray, y: np.ndarray, fp: np.ndarray, waves: tuple[float, ...], k: int
) -> np.ndarray:
    acc = np.zeros(x.shape, dtype=np.float32)
    norm = 0.0
    amp = 1.0
    fp_min = float(fp.min()) if fp.size else 1.0
    for i, lam in enumerate(waves):
        norm += amp
        if lam > 2.0 * fp_min:  # skip octaves every pixel is too coarse to show
            w = _lod(lam, fp) * amp
            acc += w * (world.noise.octave(x, y, lam, k + i) - 0.5)
        amp *= 0.8
    out: np.ndarray = acc / norm
    return out


def shade_points(
    world: World, p: np.ndarray, footprint: np.ndarray, a: np.ndarray | None = None
) -> np.ndarray:
    """Object colour (BGR in [0, 1], before water) of world points ``p`` (N, 3) seen with a
    pixel footprint (m); ``a`` the points' attributes if already looked up."""
    x, y = p[:, 0], p[:, 1]
    if a is None:
        a = world.attributes(x, y)
    coral = a[:, ATTR_CORAL : ATTR_CORAL + 1]
    rock = a[:, ATTR_ROCK : ATTR_ROCK + 1]
    sand_w = np.clip(1.0 - coral - rock, 0.0, 1.0)
    # coral: palette by hue, multi-colour blotches and polyps down to 6 mm
    hue = np.clip(a[:, ATTR_HUE] * 1.6 - 0.3, 0.0, 0.999) * (len(_PALETTE) - 1)
    hi = hue.astype(np.int32)
    hf = (hue - hi)[:, None]
    base = _PALETTE[hi] * (1 - hf) + _PALETTE[hi + 1] * hf
    detail = _octaves(world, x, y, footprint, (0.11, 0.05, 0.025, 0.012, 0.006), k=20)
    blotch = world.noise.octave(x, y, 0.3, 31)[:, None]
    alt = _PALETTE[(hi + 2) % len(_PALETTE)]
    coral_c = (base * (1 - blotch) + alt * blotch) * (1.0 + 2.2 * detail[:, None])
    rock_d = _octaves(world, x, y, footprint, (0.2, 0.07, 0.03), k=40)
    rock_c = _ROCK * (1.0 + 1.2 * rock_d[:, None])
    sand_d = _octaves(world, x, y, footprint, (0.6, 0.25), k=50)
    sand_c = _SAND * (1.0 + 0.06 * sand_d[:, None])
    col = coral * coral_c + rock * rock_c + sand_w * sand_c
    out: np.ndarray = col * a[:, ATTR_SHADE : ATTR_SHADE + 1]
    return out


def render(
    world: World,
    cam: PinholeCamera,
    position: np.ndarray,
    R_wb: np.ndarray,
    rng: np.random.Generator | None = None,
    noise_sigma: float = 0.0,
) -> Render:
    """Render ``cam`` at the body pose (world position, body-to-world rotation).

    Pixel noise of ``noise_sigma`` 8-bit levels is added with ``rng`` when given."""
    cfg = cam.config
    h, w = cfg.height, cfg.width
    dirs = cam.world_rays(R_wb)
    o = np.asarray(position, dtype=np.float64)
    vis = world.params.visibility_m
    t_max = min(cfg.max_range_m, 3.0 * vis)
    t = (cast_rays_steep if cam.name == "down" else cast_rays)(world, o, dirs, t_max)
    hit = np.isfinite(t)
    water = np.asarray(world.params.water_bgr, dtype=np.float32)
    # open water: brighter looking up, darker looking down
    img = water[None, :] * (0.75 + 0.35 * dirs[:, 2:3].astype(np.float32))
    img = img.astype(np.float32)
    coral = np.zeros(h * w, dtype=bool)
    if hit.any():
        th = t[hit]
        p = o + dirs[hit] * th[:, None]
        fp = (th * cam.pixel_angle() / np.maximum(np.abs(dirs[hit, 2]), 0.3)).astype(np.float32)
        a = world.attributes(p[:, 0], p[:, 1])
        col = shade_points(world, p, fp, a)
        th32 = th.astype(np.float32)
        trans = np.exp(-(th32[:, None] * (_ATTEN_BGR / vis)))
        trans *= np.minimum((t_max - th32) / (0.3 * t_max), 1.0)[:, None]  # fade out at t_max
        if th.size == t.size:  # every ray hit: no scatter needed
            img = col * trans + img * (1.0 - trans)
            coral = a[:, ATTR_CORAL] >= 0.5
        else:
            img[hit] = col * trans + img[hit] * (1.0 - trans)
            coral[hit] = a[:, ATTR_CORAL] >= 0.5
    img8 = img * 255.0
    if rng is not None and noise_sigma > 0:
        img8 += _pixel_noise(rng, img8.size).reshape(img8.shape) * np.float32(noise_sigma)
    out = np.clip(img8, 0, 255).astype(np.uint8).reshape(h, w, 3)
    return Render(out, t.reshape(h, w), coral.reshape(h, w))
