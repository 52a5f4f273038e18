"""Rendering: ray-cast a camera's pixels, texture the hits procedurally, attenuate by water.

Texture is a function of the world point (x, y) (value-noise octaves from 0.5 m down to 6 mm),
filtered by each pixel's footprint so it does not alias; colours are BGR in [0, 1] before
attenuation ``I = I_obj * exp(-beta * d) + water * (1 - exp(-beta * d))`` with per-channel
``beta = k_bgr / visibility``.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.sim.camera import PinholeCamera
from pipelines.sim.raycast import cast_rays_fan, cast_rays_steep
from pipelines.sim.world import ATTR_CORAL, ATTR_HUE, ATTR_ROCK, ATTR_SHADE, World

__all__ = ["Render", "encode_jpeg", "render"]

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


class Render:
    """A rendered view: BGR uint8 image, per-pixel hit distance (m, inf = water), coral mask."""

    __slots__ = ("image", "distance", "coral")

    def __init__(self, image: np.ndarray, distance: np.ndarray, coral: np.ndarray) -> None:
        self.image = image
        self.distance = distance
        self.coral = coral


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
    pixel footprint (m); ``a`` the points' attributes if already looked up. Each material's
    texture is evaluated only where that material has weight."""
    x = p[:, 0].astype(np.float32)  # the noise works in float32 anyway
    y = p[:, 1].astype(np.float32)
    if a is None:
        a = world.attributes(x, y)
    coral = a[:, ATTR_CORAL]
    rock = a[:, ATTR_ROCK]
    sand_w = np.clip(1.0 - coral - rock, 0.0, 1.0)
    col = np.zeros((x.size, 3), dtype=np.float32)
    nz = world.noise
    i = _where(coral > 0)
    if i is not None:  # coral: palette by hue, multi-colour blotches and polyps down to 6 mm
        xi, yi = _sub(x, i), _sub(y, i)
        hue = np.clip(_sub(a[:, ATTR_HUE], i) * 1.6 - 0.3, 0.0, 0.999) * (len(_PALETTE) - 1)
        hi = hue.astype(np.int32)
        hf = (hue - hi)[:, None]
        base = _PALETTE[hi] * (1 - hf) + _PALETTE[hi + 1] * hf
        detail = _octaves(world, xi, yi, _sub(footprint, i), (0.11, 0.05, 0.025, 0.012, 0.006), 20)
        blotch = nz.octave(xi, yi, 0.3, 31)[:, None]
        alt = _PALETTE[(hi + 2) % len(_PALETTE)]
        coral_c = (base * (1 - blotch) + alt * blotch) * (1.0 + 2.2 * detail[:, None])
        _add(col, i, _sub(coral, i)[:, None] * coral_c)
    i = _where(rock > 0)
    if i is not None:
        rock_d = _octaves(world, _sub(x, i), _sub(y, i), _sub(footprint, i), (0.2, 0.07, 0.03), 40)
        _add(col, i, _sub(rock, i)[:, None] * (_ROCK * (1.0 + 1.2 * rock_d[:, None])))
    i = _where(sand_w > 0)
    if i is not None:
        sand_d = _octaves(world, _sub(x, i), _sub(y, i), _sub(footprint, i), (0.6, 0.25), 50)
        _add(col, i, _sub(sand_w, i)[:, None] * (_SAND * (1.0 + 0.06 * sand_d[:, None])))
    col *= a[:, ATTR_SHADE : ATTR_SHADE + 1]
    return col


def _where(mask: np.ndarray) -> np.ndarray | slice | None:
    """Indices where ``mask`` holds: ``None`` for none, a full slice for all."""
    i = np.flatnonzero(mask)
    if i.size == 0:
        return None
    return slice(None) if i.size == mask.size else i


def _sub(v: np.ndarray, i: np.ndarray | slice) -> np.ndarray:
    out: np.ndarray = v[i]
    return out


def _add(col: np.ndarray, i: np.ndarray | slice, c: np.ndarray) -> None:
    if isinstance(i, slice):
        col += c
    else:
        col[i] += c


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
    if cam.name == "down":
        t = cast_rays_steep(world, o, dirs, t_max)
    else:
        t = cast_rays_fan(world, o, dirs, t_max, pixel_angle=cam.pixel_angle())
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


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of a BGR uint8 image (OpenCV, deterministic)."""
    ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a JPEG")
    return buf.tobytes()
