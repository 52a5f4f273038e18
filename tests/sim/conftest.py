"""Fixtures of the simulator tests: a few seeded worlds (built once) and a short real log."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.sim import SimConfig, World, swim


@pytest.fixture(scope="session")
def calm_world() -> World:
    return World.from_preset("calm", 7)


@pytest.fixture(scope="session")
def surge_world() -> World:
    return World.from_preset("surge", 7)


@pytest.fixture(scope="session")
def blind_config() -> SimConfig:
    """Every sensor but the cameras (fast physics-only runs)."""
    return SimConfig(render_front=False, render_down=False)


@pytest.fixture(scope="session")
def short_log(tmp_path_factory: pytest.TempPathFactory, surge_world: World) -> Path:
    """A 12-second surge log with every sensor on at default resolution."""
    out = tmp_path_factory.mktemp("log") / "short.mcap"
    swim(surge_world, seed=7, seconds=12.0, out=out)
    return out
