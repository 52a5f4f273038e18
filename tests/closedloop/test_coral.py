"""The coral visible (``World.coral_fraction``, fast casters) against the slow reference
caster at random poses over the reef."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.sim import PinholeCamera, cast_rays_reference, rotation
from tests.closedloop.conftest import SMALL


def test_coral_fraction_matches_the_reference_caster(world: Any) -> None:
    rng = np.random.default_rng(1)
    ys, xs = np.nonzero(world.coral_mask[::8, ::8])
    for _ in range(12):
        i = int(rng.integers(len(xs)))
        x, y = xs[i] * world.cell * 8, ys[i] * world.cell * 8
        z = float(world.height(np.array([x]), np.array([y]))[0]) + rng.uniform(0.5, 3.0)
        R = rotation(rng.uniform(-np.pi, np.pi), np.deg2rad(rng.uniform(-25.0, 25.0)))
        p = np.array([x, y, z])
        for cam, cfg in (("front", SMALL.front), ("down", SMALL.down)):
            got = world.coral_fraction(p, R, cam, cfg, stride=4)
            d = PinholeCamera.make(cam, cfg).world_rays(R, stride=4)
            t = cast_rays_reference(world, p, d, cfg.max_range_m)
            hit = np.isfinite(t)
            q = p + d[hit] * t[hit, None]
            ref = world.is_coral(q[:, 0], q[:, 1]).sum() / t.size
            assert abs(got - ref) <= 2.0 / t.size + 1e-12, (cam, got, ref)
