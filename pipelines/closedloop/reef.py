"""The ``Reef`` backend: the simulator's world, driven through the simulator's own step API.

Every control period is one ``pipelines.sim.SimEnv.step``: the simulator's motion model (its
water current, its substeps), its collision detection (``StepResult.collided``; a terrain
contact ends the episode, an edge contact is leaving the world) and its front image, rendered
with pixel noise and JPEG-compressed exactly as a log holds it. The coral visible is the coral
fraction of the front and down views at the true pose (``World.coral_fraction`` on every
``coral_stride``-th pixel), as the paper measured it; ``Replay`` uses the same estimator.
"""

from __future__ import annotations

import functools
import importlib
import json
from typing import Any

import numpy as np

from pipelines.closedloop.config import EpisodeConfig, MissionConfig
from pipelines.closedloop.env import NavEnv, Observation, StepOutcome, mission_from
from pipelines.closedloop.errors import SimulatorUnavailableError
from pipelines.closedloop.missions import Bounds, Mission

__all__ = ["ReefBackend", "ReefEnv", "load_world", "reef_sim_config"]


def _sim() -> Any:
    try:
        return importlib.import_module("pipelines.sim")
    except ImportError as e:  # pragma: no cover - depends on the sim package being present
        raise SimulatorUnavailableError(f"pipelines.sim is not available: {e}") from None


@functools.lru_cache(maxsize=4)
def load_world(preset: str, seed: int, overrides_json: str = "{}") -> Any:
    """The simulator's world of ``preset`` and ``seed`` (cached: building one takes seconds)."""
    return _sim().World.from_preset(preset, seed, **json.loads(overrides_json))


def reef_sim_config(
    sim_config: Any = None, *, control_hz: float = 6.0, render_front: bool = True
) -> Any:
    """The ``SimConfig`` a Reef episode runs: ``sim_config`` (or the simulator's defaults) at
    the episode's control rate, without the down camera's images (nothing looks at them)."""
    cfg = sim_config if sim_config is not None else _sim().SimConfig()
    return cfg.model_copy(
        update={"control_hz": control_hz, "render_down": False, "render_front": render_front}
    )


class ReefBackend:
    """The simulator's world as an environment backend (world metres, sim world frame)."""

    def __init__(
        self,
        world: Any,
        *,
        sim_config: Any = None,
        control_hz: float = 6.0,
        render_images: bool = True,
        start_altitude_m: float = 1.5,
        coral_stride: int = 8,
    ) -> None:
        sim = _sim()
        self.world = world
        self.sim_config = reef_sim_config(
            sim_config, control_hz=control_hz, render_front=render_images
        )
        self.control_hz = float(control_hz)
        self.sim = sim.SimEnv(world, self.sim_config)
        self.render_images = render_images
        self.start_altitude_m = start_altitude_m
        self.coral_stride = coral_stride
        self.bounds = Bounds(0.0, float(world.size), 0.0, float(world.size))
        fc = self.sim_config.front
        self.image_shape = (int(fc.height), int(fc.width), 3)
        self._blank = np.zeros(self.image_shape, np.uint8)
        self._front: np.ndarray | None = None

    def reset(self, mission: Mission, seed: int) -> Any:
        """Start the simulator at the mission's start: at ``start_z``, or ``start_altitude_m``
        above the highest terrain within 1.5 m (so a start is never inside a coral head);
        ``seed`` seeds the simulator's run (current, pixel noise)."""
        x, y = mission.start_xy
        ground = float(self.world.height(np.array([x]), np.array([y]))[0])
        if mission.start_z is not None:
            z = float(mission.start_z)
        else:
            a = np.linspace(-1.5, 1.5, 7)
            gx, gy = np.meshgrid(x + a, y + a)
            z = float(np.max(self.world.height(gx, gy))) + self.start_altitude_m
        obs = self.sim.reset(
            int(seed) % 2**32, start=(float(x), float(y), z - ground, float(mission.start_yaw))
        )
        self._front = obs.front
        return obs.state

    def step(self, yaw_class: int, pitch_class: int) -> StepOutcome:
        """One ``SimEnv.step``; its new collisions say terrain contact or the world's edge."""
        n = len(self.sim.collisions)
        res = self.sim.step(yaw_class, pitch_class, "policy")
        self._front = res.obs.front
        kinds = {c.kind for c in self.sim.collisions[n:]} if res.collided else set()
        return StepOutcome(res.obs.state, "terrain" in kinds, "edge" in kinds)

    def observe(self, state: Any) -> Observation:
        """The simulator's current front frame (decoded JPEG) and the coral fractions."""
        R, p = state.R_wb, state.position
        image = self._front if self._front is not None else self._blank
        cfg, k = self.sim_config, self.coral_stride
        front = self.world.coral_fraction(p, R, "front", cfg.front, stride=k)
        down = self.world.coral_fraction(p, R, "down", cfg.down, stride=k)
        return Observation(image, float(front), float(down))


class ReefEnv(NavEnv):
    """``nav2goal/Reef-v0``: the simulator's world; give a goal or waypoints with a start
    ``(x, y, yaw)``, or a :class:`Mission`, or nothing (a random goal at each reset)."""

    def __init__(
        self,
        *,
        world: Any = None,
        preset: str = "calm",
        world_seed: int = 0,
        world_overrides: dict[str, Any] | None = None,
        mission: Mission | None = None,
        goal: tuple[float, float] | None = None,
        waypoints: Any = None,
        start: tuple[float, float, float] | None = None,
        config: EpisodeConfig | None = None,
        mission_config: MissionConfig | None = None,
        sim_config: Any = None,
        render_images: bool = True,
        render_mode: str | None = None,
    ) -> None:
        cfg = config or EpisodeConfig()
        if world is None:
            world = load_world(
                preset, int(world_seed), json.dumps(world_overrides or {}, sort_keys=True)
            )
        backend = ReefBackend(
            world,
            sim_config=sim_config,
            control_hz=cfg.control_hz,
            render_images=render_images,
            start_altitude_m=cfg.start_altitude_m,
            coral_stride=cfg.coral_stride,
        )
        super().__init__(
            backend, mission_from(mission, goal, waypoints, start), cfg, mission_config, render_mode
        )
