"""The gymnasium environment shared by ``Reef`` and ``Replay``: a mission and a backend that
moves the robot (the simulator's own step API in Reef, the simulator's kinematics in Replay).

Observation: ``{"image": HxWx3 uint8 BGR front frame, "goal": (gx, gy) float32 metres in the
planar body frame}`` (the active waypoint). Action: ``MultiDiscrete([7, 7])``, index ``i`` is
class ``i - 3`` (yaw, pitch). Reward: the coral visible this step (mean of the front and down
cameras' coral fractions). An episode ends on collision, on completing the mission
(terminated), on leaving the world or the logged support, or at the time limit
``time_slack * mission length / speed + time_margin_s`` (truncated); ``info["end_reason"]``
says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pipelines.closedloop.config import EpisodeConfig, MissionConfig
from pipelines.closedloop.missions import Bounds, Mission, random_goal_missions
from pipelines.sim.robot import RobotState

__all__ = ["Backend", "NavEnv", "Observation", "StepOutcome", "goal_in_body", "mission_from"]


def goal_in_body(state: RobotState, goal_xy: np.ndarray) -> np.ndarray:
    """World point -> planar body frame at the robot (x forward, y left), metres."""
    dx = float(goal_xy[0]) - float(state.position[0])
    dy = float(goal_xy[1]) - float(state.position[1])
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    return np.array([c * dx + s * dy, -s * dx + c * dy])


@dataclass(frozen=True)
class Observation:
    """What a backend sees at a pose: the front image (None: out of the logged support) and
    the coral fractions of the front and down views (NaN where unknown)."""

    image: np.ndarray | None
    coral_front: float
    coral_down: float


@dataclass(frozen=True)
class StepOutcome:
    """A backend's control period: the new true state (the simulator's ``RobotState``, world
    metres, radians, ``t`` seconds since the start), whether the robot hit the terrain, and
    whether it reached the world's edge."""

    state: RobotState
    collided: bool = False
    left_world: bool = False


class Backend(Protocol):
    """A world the environment drives the robot in (the simulator's, or a replayed log)."""

    bounds: Bounds
    image_shape: tuple[int, int, int]
    control_hz: float

    def reset(self, mission: Mission, seed: int) -> RobotState: ...

    def step(self, yaw_class: int, pitch_class: int) -> StepOutcome: ...

    def observe(self, state: RobotState) -> Observation: ...


def mission_from(
    mission: Mission | None = None,
    goal: tuple[float, float] | None = None,
    waypoints: Any = None,
    start: tuple[float, float, float] | None = None,
) -> Mission | None:
    """A mission from a goal or a waypoint sequence and a start ``(x, y, yaw)``."""
    if mission is not None:
        return mission
    if goal is None and waypoints is None:
        return None
    if start is None:
        raise ValueError("a goal or waypoints need a start (x, y, yaw)")
    wps = np.asarray([goal] if goal is not None else waypoints, dtype=np.float64)
    kind = "pair" if len(wps) == 1 else "waypoints"
    return Mission(kind, kind, (float(start[0]), float(start[1])), float(start[2]), wps)


class NavEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Drive the robot through a mission's waypoints in a backend (see the module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 6}

    def __init__(
        self,
        backend: Backend,
        mission: Mission | None = None,
        config: EpisodeConfig | None = None,
        mission_config: MissionConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.backend = backend
        self.config = config or EpisodeConfig()
        self.mission_config = mission_config or MissionConfig()
        self._default_mission = mission
        self.render_mode = render_mode
        h, w, c = backend.image_shape
        self.observation_space = spaces.Dict(  # type: ignore[assignment]
            {
                "image": spaces.Box(0, 255, (h, w, c), np.uint8),
                "goal": spaces.Box(-1e4, 1e4, (2,), np.float32),
            }
        )
        self.action_space = spaces.MultiDiscrete([7, 7])
        if abs(backend.control_hz - self.config.control_hz) > 1e-9:
            raise ValueError(
                f"control_hz: the episode's {self.config.control_hz} differs from the "
                f"backend's {backend.control_hz}"
            )
        self.dt_s = 1.0 / self.config.control_hz
        self.mission: Mission | None = None
        self.state: RobotState | None = None
        self._image = np.zeros((h, w, c), np.uint8)

    # ------------------------------------------------------------------ helpers
    def _obs(self) -> dict[str, np.ndarray]:
        assert self.state is not None and self.mission is not None
        k = min(self.wp_index, len(self.mission.waypoints) - 1)
        g = goal_in_body(self.state, self.mission.waypoints[k])
        return {"image": self._image, "goal": g.astype(np.float32)}

    def _distance(self) -> float:
        assert self.state is not None and self.mission is not None
        k = min(self.wp_index, len(self.mission.waypoints) - 1)
        return float(np.hypot(*(self.mission.waypoints[k] - self.state.position[:2])))

    def _advance_waypoints(self) -> int:
        """Mark every waypoint within reach as reached (in order); returns how many now."""
        assert self.mission is not None
        n = 0
        while (
            self.wp_index < len(self.mission.waypoints) and self._distance() <= self.config.reach_m
        ):
            self.wp_index += 1
            n += 1
        return n

    def _info(self, coral: float, collision: bool, reason: str | None) -> dict[str, Any]:
        assert self.state is not None and self.mission is not None
        s = self.state
        x, y, z = (float(v) for v in s.position)
        return {
            "t_s": float(s.t),
            "pose": (x, y, z, float(s.yaw), float(s.pitch)),
            "coral_visible": coral,
            "coral_front": self._coral[0],
            "coral_down": self._coral[1],
            "collision": collision,
            "distance_m": self._distance(),
            "waypoint_index": self.wp_index,
            "waypoints_reached": self.wp_index,
            "n_waypoints": len(self.mission.waypoints),
            "out_of_support": self.out_of_support,
            "time_limit_s": self.time_limit_s,
            "end_reason": reason,
        }

    def _look(self) -> tuple[bool, float]:
        """Observe at the current pose: (in support, coral visible)."""
        assert self.state is not None
        ob = self.backend.observe(self.state)
        self._coral = (ob.coral_front, ob.coral_down)
        if ob.image is None:
            return False, 0.0
        self._image = ob.image
        vals = [v for v in self._coral if np.isfinite(v)]
        return True, float(np.mean(vals)) if vals else float("nan")

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start a mission: ``options["mission"]``, else the env's, else a random goal drawn
        from the env's seeded generator."""
        super().reset(seed=seed)
        mission = (options or {}).get("mission") or self._default_mission
        if mission is None:
            s = int(self.np_random.integers(2**31 - 1))
            mission = random_goal_missions(1, self.backend.bounds, self.mission_config, s)[0]
        self.mission = mission
        sim_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self.state = self.backend.reset(mission, sim_seed)
        self.wp_index = 0
        self.out_of_support = 0
        self.time_limit_s = (
            self.config.time_slack * mission.length_m / self.config.speed_mps
            + self.config.time_margin_s
        )
        ok, coral = self._look()
        if not ok:
            self.out_of_support += 1
        self._start_ok = ok
        return self._obs(), self._info(coral, False, None if ok else "out_of_support")

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.state is None or self.mission is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.int64).reshape(-1)
        if a.shape != (2,) or not self.action_space.contains(a):
            raise ValueError(f"action must be two indices in 0..6 (class + 3), got {action!r}")
        yaw_c, pitch_c = int(a[0]) - 3, int(a[1]) - 3
        out = self.backend.step(yaw_c, pitch_c)
        self.state = out.state
        collision = out.collided
        inner = self.backend.bounds.shrink(self.config.edge_margin_m)
        inside = not out.left_world and bool(inner.contains(self.state.position[:2])[0])
        ok, coral = self._look() if inside and not collision else (True, 0.0)
        if inside and not collision:
            self._advance_waypoints()
        terminated = truncated = False
        reason: str | None = None
        if collision:
            terminated, reason = True, "collision"
        elif not inside:
            truncated, reason = True, "left_world"
        elif not ok:
            self.out_of_support += 1
            truncated, reason = True, "out_of_support"
        elif self.wp_index >= len(self.mission.waypoints):
            terminated, reason = True, "reached"
        elif self.state.t >= self.time_limit_s - 1e-9:
            truncated, reason = True, "time_limit"
        reward = coral if np.isfinite(coral) else 0.0
        return self._obs(), reward, terminated, truncated, self._info(coral, collision, reason)

    def render(self) -> np.ndarray | None:
        return self._image if self.render_mode == "rgb_array" else None
