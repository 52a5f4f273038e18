"""The ``Reef`` backend: the simulator's world (``pipelines.sim``), rendered.

The front image is rendered by the simulator's ray caster; the coral visible is the coral
fraction of the front and down views by the world's ray casting (``World.coral_fraction`` on
every ``coral_stride``-th pixel), as the paper measured it; ``Replay`` uses the same estimator.
"""

from __future__ import annotations

import functools
import importlib
import math
from typing import Any

import numpy as np

from pipelines.closedloop.config import EpisodeConfig, MissionConfig
from pipelines.closedloop.env import NavEnv, Observation, mission_from
from pipelines.closedloop.errors import SimulatorUnavailableError
from pipelines.closedloop.missions import Bounds, Mission
from pipelines.closedloop.robot import RobotParams, RobotState, rotation_wb

__all__ = ["ReefBackend", "ReefEnv", "load_world", "robot_params_from_sim"]


def _sim() -> Any:
    try:
        config = importlib.import_module("pipelines.sim.config")
        render = importlib.import_module("pipelines.sim.render")
        world = importlib.import_module("pipelines.sim.world")
        PinholeCamera = importlib.import_module("pipelines.sim.camera").PinholeCamera
    except ImportError as e:  # pragma: no cover - depends on the sim package being present
        raise SimulatorUnavailableError(f"pipelines.sim is not available: {e}") from None
    return config, render, world, PinholeCamera


@functools.lru_cache(maxsize=4)
def load_world(preset: str, seed: int, overrides_json: str = "{}") -> Any:
    """The simulator's world of ``preset`` and ``seed`` (cached: building one takes seconds)."""
    import json

    _, _, world, _ = _sim()
    return world.World.from_preset(preset, seed, **json.loads(overrides_json))


def robot_params_from_sim(
    sim_config: Any = None, current_xy: tuple[float, float] = (0.0, 0.0)
) -> RobotParams:
    """:class:`RobotParams` from the simulator's ``SimConfig`` (its defaults when None)."""
    config, _, _, _ = _sim()
    rc = (sim_config or config.SimConfig()).robot
    return RobotParams(
        thrust_mps=rc.thrust_mps,
        yaw_rate_per_class=math.radians(rc.yaw_rate_per_class_deg),
        pitch_per_class=math.radians(rc.pitch_per_class_deg),
        yaw_tau_s=rc.yaw_tau_s,
        pitch_tau_s=rc.pitch_tau_s,
        min_depth_m=rc.min_depth_m,
        current_xy=current_xy,
    )


class ReefBackend:
    """The simulator's world as an environment backend (world metres, sim world frame)."""

    def __init__(
        self,
        world: Any,
        *,
        sim_config: Any = None,
        render_images: bool = True,
        start_altitude_m: float = 1.5,
        coral_stride: int = 8,
        image_noise_seed: int | None = None,
    ) -> None:
        config, render, _, camera = _sim()
        self.world = world
        self.sim_config = sim_config or config.SimConfig()
        self.render_images = render_images
        self.start_altitude_m = start_altitude_m
        self.coral_stride = coral_stride
        self._render = render.render
        self.front = camera.make("front", self.sim_config.front)
        self.bounds = Bounds(0.0, float(world.size), 0.0, float(world.size))
        fc = self.sim_config.front
        self.image_shape = (int(fc.height), int(fc.width), 3)
        self.params = robot_params_from_sim(self.sim_config)
        self.radius_m = float(self.sim_config.robot.radius_m)
        self._blank = np.zeros(self.image_shape, np.uint8)

    def start_state(self, mission: Mission) -> RobotState:
        """The mission's start at ``start_z`` or ``start_altitude_m`` above the highest terrain
        within 1.5 m (so a start is never inside a coral head)."""
        x, y = mission.start_xy
        if mission.start_z is not None:
            z = float(mission.start_z)
        else:
            a = np.linspace(-1.5, 1.5, 7)
            gx, gy = np.meshgrid(x + a, y + a)
            z = float(np.max(self.world.height(gx, gy))) + self.start_altitude_m
        z = min(z, -self.params.min_depth_m)
        return RobotState(float(x), float(y), z, float(mission.start_yaw))

    def observe(self, state: RobotState) -> Observation:
        R = rotation_wb(state.yaw, state.pitch)
        p = state.position
        image = (
            self._render(self.world, self.front, p, R).image if self.render_images else self._blank
        )
        front = self.world.coral_fraction(
            p, R, "front", self.sim_config.front, stride=self.coral_stride
        )
        down = self.world.coral_fraction(
            p, R, "down", self.sim_config.down, stride=self.coral_stride
        )
        return Observation(image, float(front), float(down))

    def collides(self, state: RobotState) -> bool:
        return bool(
            np.asarray(self.world.collides(state.position[None], self.radius_m)).reshape(-1)[0]
        )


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
        import json

        cfg = config or EpisodeConfig()
        if world is None:
            world = load_world(
                preset, int(world_seed), json.dumps(world_overrides or {}, sort_keys=True)
            )
        backend = ReefBackend(
            world,
            sim_config=sim_config,
            render_images=render_images,
            start_altitude_m=cfg.start_altitude_m,
            coral_stride=cfg.coral_stride,
        )
        super().__init__(
            backend, mission_from(mission, goal, waypoints, start), cfg, mission_config, render_mode
        )
