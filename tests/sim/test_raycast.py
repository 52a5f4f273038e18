"""The fast ray casters against a slow fine-step reference on the reef, and against the exact
ray-plane intersection on tilted planes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.sim import CameraConfig, PinholeCamera, World, rotation
from pipelines.sim.raycast import (
    cast_rays,
    cast_rays_fan,
    cast_rays_reference,
    cast_rays_steep,
    radial_samples,
)
from pipelines.sim.render import render


def _coral_spot(world: World, k: int) -> tuple[float, float]:
    ys, xs = np.nonzero(world.coral_mask)
    ok = world.inside(xs * world.cell, ys * world.cell, 20.0)
    xs, ys = xs[ok], ys[ok]
    i = (k * 7919 + len(xs) // 3) % len(xs)
    return float(xs[i] * world.cell), float(ys[i] * world.cell)


def _compare(world: World, fast: np.ndarray, ref: np.ndarray, dirs: np.ndarray, o: np.ndarray):
    """Fractions of pixels where hit/miss differs, where the distance differs by > 2 cm, where
    the coral/not-coral label differs; median distance error (m) where both hit."""
    hf, hr = np.isfinite(fast), np.isfinite(ref)
    both = hf & hr
    err = np.abs(fast[both] - ref[both])

    def coral(t: np.ndarray, hit: np.ndarray) -> np.ndarray:
        lab = np.zeros(t.size, dtype=bool)
        p = o + dirs[hit] * t[hit, None]
        lab[hit] = world.is_coral(p[:, 0], p[:, 1])
        return lab

    n = fast.size
    return (
        float(np.sum(hf != hr) / n),
        float(np.sum(err > 0.02) / n),
        float(np.sum(coral(fast, hf) != coral(ref, hr)) / n),
        float(np.median(err)) if err.size else 0.0,
    )


@pytest.mark.parametrize(("k", "yaw", "pitch", "alt"), [(0, 0.3, -0.4, 1.2), (1, 2.0, 0.0, 0.8)])
def test_front_fan_caster_matches_fine_reference(
    calm_world: World, k: int, yaw: float, pitch: float, alt: float
) -> None:
    w = calm_world
    cam = PinholeCamera.make("front", CameraConfig())
    x, y = _coral_spot(w, k)
    o = np.array([x, y, float(w.height(x, y)) + alt])
    R = rotation(yaw, pitch)
    dirs = cam.world_rays(R)
    t_max = min(cam.config.max_range_m, 3.0 * w.params.visibility_m)
    fast = cast_rays_fan(w, o, dirs, t_max, pixel_angle=cam.pixel_angle())
    sub = dirs.reshape(120, 160, 3)[::2, ::2].reshape(-1, 3)  # every other row and column
    ref = cast_rays_reference(w, o, sub, t_max)
    fast_sub = fast.reshape(120, 160)[::2, ::2].ravel()
    miss, far, label, med = _compare(w, fast_sub, ref, sub, o)
    assert np.isfinite(fast).mean() > 0.3  # the view does see the reef
    assert miss < 0.005, miss
    assert far < 0.015, far
    assert label < 0.01, label
    assert med < 0.002, med
    # the renderer uses it: its distance image is the fan caster's
    assert np.array_equal(render(w, cam, o, R).distance.ravel(), fast)


@pytest.mark.parametrize(("k", "yaw", "pitch", "alt"), [(2, 0.7, 0.3, 1.0), (3, -1.2, -0.3, 2.0)])
def test_down_caster_matches_fine_reference(
    calm_world: World, k: int, yaw: float, pitch: float, alt: float
) -> None:
    w = calm_world
    cam = PinholeCamera.make("down", CameraConfig())
    x, y = _coral_spot(w, k)
    o = np.array([x, y, float(w.height(x, y)) + alt])
    dirs = cam.world_rays(rotation(yaw, pitch), stride=2)
    fast = cast_rays_steep(w, o, dirs, 24.0)
    ref = cast_rays_reference(w, o, dirs, 24.0)
    miss, far, label, med = _compare(w, fast, ref, dirs, o)
    assert miss == 0.0 and far < 0.01 and label < 0.01 and med < 0.001, (miss, far, label, med)


def test_wide_fans_use_the_conservative_caster(calm_world: World) -> None:
    """A camera looking straight down has rays at every azimuth: the fan caster hands them to
    cast_rays, which agrees with the reference."""
    w = calm_world
    x, y = _coral_spot(w, 4)
    o = np.array([x, y, float(w.height(x, y)) + 1.5])
    cam = PinholeCamera.make("down", CameraConfig())
    dirs = cam.world_rays(rotation(0.0, 0.0), stride=8)
    fan = cast_rays_fan(w, o, dirs, 24.0, pixel_angle=8 * cam.pixel_angle())
    assert np.array_equal(fan, cast_rays(w, o, dirs, 24.0))
    ref = cast_rays_reference(w, o, dirs, 24.0)
    assert np.max(np.abs(fan - ref)) < 0.02


class TiltedPlane:
    """Terrain ``z = c + a x + b y`` with the bounds the casters need (exact ones)."""

    block_m = 1.0

    def __init__(self, a: float, b: float, c: float, size: float = 200.0) -> None:
        self.a, self.b, self.c = a, b, c
        self.slope = math.hypot(a, b)
        self.z_max = c + abs(a) * size + abs(b) * size

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out: np.ndarray = self.c + self.a * np.asarray(x) + self.b * np.asarray(y)
        return out

    def block_bounds(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        reach = 1.5 * self.block_m * (abs(self.a) + abs(self.b))
        return np.full(np.shape(x), self.slope), self.height(x, y) + reach

    def coarse_zmax(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out: np.ndarray = self.height(x, y) + 12.0 * self.block_m * (abs(self.a) + abs(self.b))
        return out

    def height_and_slope(
        self, x: np.ndarray, y: np.ndarray, ux: np.ndarray, uy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return self.height(x, y), self.a * ux + self.b * uy


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(0.3, 4.0),
    st.floats(-math.pi, math.pi),
    st.floats(-0.5, 0.5),
)
def test_fan_caster_hits_a_tilted_plane_exactly(
    a: float, b: float, alt: float, yaw: float, pitch: float
) -> None:
    plane = TiltedPlane(a, b, -12.0)
    o = np.array([100.0, 100.0, float(plane.height(100.0, 100.0)) + alt])
    cam = PinholeCamera.make("front", CameraConfig(width=64, height=48))
    dirs = cam.world_rays(rotation(yaw, pitch))
    t = cast_rays_fan(plane, o, dirs, 25.0, pixel_angle=cam.pixel_angle())
    # exact: o_z + t d_z = c + a (o_x + t d_x) + b (o_y + t d_y)
    closing = a * dirs[:, 0] + b * dirs[:, 1] - dirs[:, 2]
    with np.errstate(divide="ignore"):
        exact = np.where(closing > 0, (o[2] - plane.height(o[0], o[1])) / closing, np.inf)
    exact[exact > 25.0] = np.inf
    inside = np.isfinite(exact) & (exact < 24.5)  # away from the range cut
    assert np.array_equal(np.isfinite(t[inside]), np.ones(inside.sum(), dtype=bool))
    assert np.allclose(t[inside], exact[inside], atol=1e-3, rtol=1e-4)
    assert np.all(~np.isfinite(t[~np.isfinite(exact)]))


def test_radial_samples_spacing() -> None:
    r = radial_samples(20.0, 0.04, 0.012)
    assert r[0] == pytest.approx(0.04) and r[-1] >= 20.0 and r[-2] < 20.0
    assert np.allclose(np.diff(r), 0.04 + 0.012 * r[:-1])
