"""The reef: a seeded heightfield with coral patches, sand, coral heads and rocks.

World frame: x east, y north, z up (metres), origin at the map's south-west corner at the sea
surface, so ``z = -depth``. Heights are sampled on a square grid of ``cell_m`` and looked up
bilinearly; material (coral, rock, sand), colour hue and shading live on the same grid.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from pipelines.sim.config import CameraConfig, WorldParams, preset_params
from pipelines.sim.errors import WorldMetadataError
from pipelines.sim.noise import NoiseTable

__all__ = ["Heads", "World"]

# attribute channels on the grid
ATTR_SHADE, ATTR_CORAL, ATTR_ROCK, ATTR_HUE = 0, 1, 2, 3


@dataclass(frozen=True)
class Heads:
    """Coral heads and rocks: centres (n, 2) m, radii (n,) m, heights (n,) m, is_rock (n,)."""

    xy: np.ndarray
    radius: np.ndarray
    height: np.ndarray
    is_rock: np.ndarray


class World:
    """A seeded reef. Build with ``World.from_preset(name, seed)`` or ``World.from_metadata``."""

    def __init__(self, params: WorldParams, seed: int) -> None:
        self.params = params
        self.seed = int(seed)
        ss = np.random.SeedSequence([self.seed, 0x5EEF])
        rng_layout, rng_tex = (np.random.default_rng(s) for s in ss.spawn(2))
        self.noise = NoiseTable(rng_tex)
        self.size = float(params.size_m)
        self.cell = float(params.cell_m)
        self.n = int(round(self.size / self.cell)) + 1
        self.block_m = 1.0
        self._build(rng_layout)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_preset(cls, name: str, seed: int, **overrides: Any) -> World:
        """The world of preset ``name`` (calm, surge, murky, sandy) and ``seed``."""
        return cls(preset_params(name, **overrides), seed)

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any]) -> World:
        """Rebuild from a log's ``nav2goal.world`` record (or a dict of all records)."""
        rec = metadata.get("nav2goal.world", metadata)
        if not isinstance(rec, Mapping):
            raise WorldMetadataError("nav2goal.world", "is not a mapping")
        for field in ("seed", "params_json"):
            if field not in rec:
                raise WorldMetadataError(field, "missing")
        try:
            seed = int(rec["seed"])
        except ValueError as exc:
            raise WorldMetadataError("seed", f"not an integer: {rec['seed']!r}") from exc
        try:
            params = WorldParams(**json.loads(rec["params_json"]))
        except (ValueError, TypeError) as exc:
            raise WorldMetadataError("params_json", str(exc).splitlines()[0]) from exc
        return cls(params, seed)

    def metadata(self) -> dict[str, str]:
        """The ``nav2goal.world`` MCAP metadata record that rebuilds this world."""
        return self.params.to_metadata(self.seed)

    def _build(self, rng: np.random.Generator) -> None:
        p = self.params
        n, cell, size = self.n, self.cell, self.size
        xs = np.arange(n, dtype=np.float32) * cell
        X, Y = np.meshgrid(xs, xs)  # [iy, ix]
        nz = self.noise
        h = -p.base_depth_m + p.dune_amp_m * 2.0 * (nz.fbm(X, Y, 18.0, 3, k=0) - 0.5)
        h += 0.02 * (nz.octave(X * 0.3, Y, 0.25, k=3) - 0.5)  # sand ripples
        # coral patches
        margin = 6.0
        if p.patch_cluster > 0:
            centre = rng.uniform(0.3 * size, 0.7 * size, 2)
            spread = size * (0.5 - 0.38 * p.patch_cluster)
            pc = centre + rng.normal(0.0, spread * 0.5, (p.n_patches, 2))
        else:
            pc = rng.uniform(margin, size - margin, (p.n_patches, 2))
        pc = np.clip(pc, margin, size - margin)
        pr = rng.uniform(*p.patch_radius_m, p.n_patches)
        coral = np.zeros((n, n), dtype=np.float32)
        wobble = nz.fbm(X, Y, 2.5, 2, k=5) - 0.5
        for (cx, cy), r in zip(pc, pr, strict=True):
            sl = self._window(cx, cy, r * 1.4)
            d = np.hypot(X[sl] - cx, Y[sl] - cy) / r
            blob = np.clip((1.0 - d + 0.7 * wobble[sl]) * 4.0, 0.0, 1.0)
            np.maximum(coral[sl], blob, out=coral[sl])
        bumps = nz.fbm(X, Y, 0.9, 3, k=7)
        coral_h = p.coral_height_m * coral * (0.35 + 0.9 * bumps) + 0.08 * coral * nz.octave(
            X, Y, 0.18, k=11
        )
        h = h + coral_h
        # coral heads (on patches) and rocks (anywhere)
        n_heads = p.n_heads
        is_rock = rng.random(n_heads) < p.rock_fraction
        pick = rng.integers(0, p.n_patches, n_heads)
        hxy = pc[pick] + rng.normal(0.0, 1.0, (n_heads, 2)) * pr[pick, None] * 0.45
        hxy[is_rock] = rng.uniform(margin, size - margin, (int(is_rock.sum()), 2))
        hr = rng.uniform(*p.head_radius_m, n_heads)
        hh = rng.uniform(*p.head_height_m, n_heads)
        rock = np.zeros((n, n), dtype=np.float32)
        head_noise = nz.fbm(X, Y, 0.6, 2, k=13)
        for i in range(n_heads):
            cx, cy = hxy[i]
            sl = self._window(cx, cy, hr[i] * 1.2)
            d = np.hypot(X[sl] - cx, Y[sl] - cy) / hr[i]
            dome = hh[i] * np.clip(1.0 - d * d, 0.0, 1.0) ** 1.2 * (0.85 + 0.3 * head_noise[sl])
            top = h[sl].min() + dome
            mask = (dome > 0.05).astype(np.float32)
            np.maximum(h[sl], top, out=h[sl])
            if is_rock[i]:
                np.maximum(rock[sl], mask, out=rock[sl])
                coral[sl] *= 1.0 - mask
            else:
                np.maximum(coral[sl], mask, out=coral[sl])
        self.heads = Heads(hxy, hr, hh, is_rock)
        self.patch_xy, self.patch_radius = pc, pr
        # shading: Lambert from the grid normal, times a cavity term
        gy, gx = np.gradient(h, cell)
        light = np.array([0.3, 0.2, 0.93]) / np.linalg.norm([0.3, 0.2, 0.93])
        ndotl = (-gx * light[0] - gy * light[1] + light[2]) / np.sqrt(1 + gx * gx + gy * gy)
        cavity = np.clip(1.0 - 1.5 * (ndimage.uniform_filter(h, 9) - h), 0.4, 1.0)
        shade = (0.35 + 0.65 * np.clip(ndotl, 0.0, 1.0)) * cavity
        hue = nz.fbm(X, Y, 3.0, 2, k=17)
        self.heights = np.ascontiguousarray(h, dtype=np.float32)
        self._h_flat = self.heights.ravel()
        self.attrs = np.stack([shade, coral, rock, hue], axis=-1).astype(np.float32).reshape(-1, 4)
        self.z_max = float(h.max())
        self.z_min = float(h.min())
        self._build_slope_blocks(self.heights)
        self.coral_mask = coral >= 0.5

    def _build_slope_blocks(self, h: np.ndarray) -> None:
        """Per block of ``block_m``, a bound on the terrain's slope within it and its 8
        neighbours (so a ray step moving at most one block horizontally stays conservative)."""
        cell = self.cell
        dx = np.abs(np.diff(h, axis=1)) / cell  # (n, n-1)
        dy = np.abs(np.diff(h, axis=0)) / cell  # (n-1, n)
        gx = np.maximum(dx[:-1], dx[1:])  # (n-1, n-1) per bilinear patch
        gy = np.maximum(dy[:, :-1], dy[:, 1:])
        g = np.hypot(gx, gy)
        per = max(1, int(round(self.block_m / cell)))
        nb = -(-g.shape[0] // per)
        pad = np.zeros((nb * per, nb * per), dtype=np.float32)
        pad[: g.shape[0], : g.shape[1]] = g
        blocks = pad.reshape(nb, per, nb, per).max(axis=(1, 3))
        self.slope_blocks = ndimage.maximum_filter(blocks, size=3, mode="nearest").ravel()
        hp = np.full((nb * per + 1, nb * per + 1), -np.inf, dtype=np.float32)
        hp[: h.shape[0], : h.shape[1]] = h
        hb = hp[:-1, :-1].reshape(nb, per, nb, per).max(axis=(1, 3))
        hb = np.maximum(hb, hp[per::per, :-1].reshape(nb, nb, per).max(axis=2)[:, :nb])
        self.zmax_blocks = ndimage.maximum_filter(hb, size=3, mode="nearest").ravel() + 1e-3
        # a coarse level: blocks of 8 x block_m
        nb2 = -(-nb // 8)
        hp2 = np.full((nb2 * 8, nb2 * 8), -np.inf, dtype=np.float32)
        hp2[:nb, :nb] = hb
        hb2 = hp2.reshape(nb2, 8, nb2, 8).max(axis=(1, 3))
        self.zmax_coarse = ndimage.maximum_filter(hb2, size=3, mode="nearest").ravel() + 1e-3
        self._nb2 = nb2
        self._nb = nb
        self._block_scale = 1.0 / (per * cell)
        self.lipschitz = float(g.max())

    def block_bounds(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Upper bounds of the terrain slope and height within one block (``block_m``) of
        ``(x, y)``, for conservative ray stepping."""
        lim = self._nb - 1
        bx = np.multiply(x, self._block_scale, dtype=np.float32).astype(np.int32)
        by = np.multiply(y, self._block_scale, dtype=np.float32).astype(np.int32)
        np.maximum(bx, 0, out=bx)
        np.minimum(bx, lim, out=bx)
        np.maximum(by, 0, out=by)
        np.minimum(by, lim, out=by)
        by *= self._nb
        b = by + bx
        return np.take(self.slope_blocks, b), np.take(self.zmax_blocks, b)

    def coarse_zmax(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Upper bound of the terrain height within ``8 * block_m`` of ``(x, y)``."""
        lim = self._nb2 - 1
        s = self._block_scale / 8.0
        bx = np.clip((np.asarray(x) * s).astype(np.int32), 0, lim)
        by = np.clip((np.asarray(y) * s).astype(np.int32), 0, lim)
        out: np.ndarray = np.take(self.zmax_coarse, by * self._nb2 + bx)
        return out

    def _window(self, cx: float, cy: float, r: float) -> tuple[slice, slice]:
        i0 = max(0, int((cy - r) / self.cell))
        i1 = min(self.n, int((cy + r) / self.cell) + 2)
        j0 = max(0, int((cx - r) / self.cell))
        j1 = min(self.n, int((cx + r) / self.cell) + 2)
        return slice(i0, i1), slice(j0, j1)

    # ------------------------------------------------------------------ lookups
    def _index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lim = self.n - 1.0001
        fx = np.multiply(x, 1.0 / self.cell, dtype=np.float32)
        fy = np.multiply(y, 1.0 / self.cell, dtype=np.float32)
        np.maximum(fx, 0.0, out=fx)
        np.minimum(fx, lim, out=fx)
        np.maximum(fy, 0.0, out=fy)
        np.minimum(fy, lim, out=fy)
        ix = fx.astype(np.int32)
        iy = fy.astype(np.int32)
        fx -= ix
        fy -= iy
        iy *= self.n
        iy += ix
        return iy, fx, fy

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Seafloor height z (m, world) at ``(x, y)``, bilinear; clamped at the map edge."""
        x = np.asarray(x)
        shape = x.shape
        i, wx, wy = self._index(x.reshape(-1), np.asarray(y).reshape(-1))
        h = self._h_flat
        h00 = np.take(h, i)
        h10 = np.take(h, i + 1)
        i += self.n
        h01 = np.take(h, i)
        h11 = np.take(h, i + 1)
        h10 -= h00
        h11 -= h01
        h10 *= wx
        h11 *= wx
        h00 += h10  # bottom row at wx
        h01 += h11  # top row at wx
        h01 -= h00
        h01 *= wy
        h00 += h01
        return h00.reshape(shape)

    def height_and_slope(
        self, x: np.ndarray, y: np.ndarray, ux: np.ndarray, uy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and its derivative along the horizontal vector ``(ux, uy)`` at ``(x, y)``
        (1-D arrays), from the bilinear patch."""
        i, wx, wy = self._index(x, y)
        h = self._h_flat
        h00 = np.take(h, i)
        h10 = np.take(h, i + 1)
        i += self.n
        h01 = np.take(h, i)
        h11 = np.take(h, i + 1)
        ax = h10 - h00  # d/dx along the bottom row (per cell)
        bx = h11 - h01
        gx = ax + wy * (bx - ax)
        ay = h01 - h00
        by = h11 - h10
        gy = ay + wx * (by - ay)
        hgt = h00 + wx * ax + wy * (ay + wx * (bx - ax))
        return hgt, (gx * ux + gy * uy) * (1.0 / self.cell)

    def attributes(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear (shade, coral, rock, hue) at ``(x, y)``: shape ``(..., 4)``."""
        x = np.asarray(x)
        shape = x.shape
        i, wx, wy = self._index(x.reshape(-1), np.asarray(y).reshape(-1))
        a = self.attrs
        wx = wx[:, None]
        wy = wy[:, None]
        a00 = np.take(a, i, axis=0)
        a10 = np.take(a, i + 1, axis=0)
        i += self.n
        a01 = np.take(a, i, axis=0)
        a11 = np.take(a, i + 1, axis=0)
        a10 -= a00
        a11 -= a01
        a10 *= wx
        a11 *= wx
        a00 += a10
        a01 += a11
        a01 -= a00
        a01 *= wy
        a00 += a01
        return a00.reshape(*shape, 4)

    def is_coral(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether the seafloor at ``(x, y)`` is coral (bool)."""
        return self.attributes(x, y)[..., ATTR_CORAL] >= 0.5

    def inside(self, x: np.ndarray | float, y: np.ndarray | float, margin: float = 0.0) -> Any:
        """Whether ``(x, y)`` lies inside the map, at least ``margin`` metres from its edges."""
        x = np.asarray(x)
        y = np.asarray(y)
        lo, hi = margin, self.size - margin
        return (x >= lo) & (x <= hi) & (y >= lo) & (y <= hi)

    def collides(self, position: np.ndarray, radius: float = 0.25) -> Any:
        """Whether a robot of ``radius`` metres at ``position`` (..., 3) touches the terrain
        (the seafloor under it, or under 4 points of its rim) or leaves the map."""
        p = np.asarray(position, dtype=np.float64)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        clear = z - self.height(x, y)
        for dx, dy in ((radius, 0.0), (-radius, 0.0), (0.0, radius), (0.0, -radius)):
            clear = np.minimum(clear, z - self.height(x + dx, y + dy) + 0.3 * radius)
        return (clear < radius) | ~self.inside(x, y)

    def coral_fraction(
        self,
        position: np.ndarray,
        R_wb: np.ndarray,
        camera: str,
        config: CameraConfig | None = None,
        stride: int = 4,
    ) -> float:
        """Fraction of the ``camera`` ('front' or 'down') view that is coral at this pose
        (body position in world metres, body-to-world rotation), by ray casting every
        ``stride``-th pixel with the renderer's casters (the fan caster at the sampled pixels'
        spacing for the front camera, the steep caster for the down camera); open water
        counts as not coral."""
        from pipelines.sim.camera import PinholeCamera
        from pipelines.sim.raycast import cast_rays_fan, cast_rays_steep

        cam = PinholeCamera.make(camera, config or CameraConfig())
        dirs = cam.world_rays(np.asarray(R_wb), stride=stride)
        o = np.asarray(position, dtype=np.float64)
        t_max = cam.config.max_range_m
        if camera == "down":
            t = cast_rays_steep(self, o, dirs, t_max)
        else:
            t = cast_rays_fan(self, o, dirs, t_max, pixel_angle=stride * cam.pixel_angle())
        hit = np.isfinite(t)
        if not hit.any():
            return 0.0
        p = o + dirs[hit] * t[hit, None]
        return float(self.is_coral(p[:, 0], p[:, 1]).sum() / t.size)

    def top_view(self, pixels: int = 600) -> np.ndarray:
        """A BGR uint8 map of the world (north up): sand beige, coral by hue, rock grey,
        shaded by height."""
        step = max(1, self.n // pixels)
        a = self.attrs.reshape(self.n, self.n, 4)[::step, ::step]
        h = self.heights[::step, ::step]
        hn = (h - self.z_min) / max(self.z_max - self.z_min, 1e-6)
        sand = np.array([0.62, 0.76, 0.84])
        coral = np.array([0.55, 0.3, 0.75])
        rock = np.array([0.45, 0.45, 0.45])
        c = a[..., 1:2] * coral + a[..., 2:3] * rock + (1 - a[..., 1:2] - a[..., 2:3]) * sand
        img = c * (0.55 + 0.45 * hn[..., None]) * a[..., 0:1] * 1.3
        return np.ascontiguousarray(np.clip(img * 255, 0, 255).astype(np.uint8)[::-1])
