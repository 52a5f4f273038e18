"""The privileged expert (as the paper's simulation): PID steering towards the nearest coral in
the front camera's field of view using the hidden coral map, terrain following at about 1 m
above the reef, obstacle avoidance preferring pitch over yaw, and turning back at the edges."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipelines.sim.config import SimConfig
from pipelines.sim.robot import RobotState
from pipelines.sim.world import World

__all__ = [
    "Expert",
    "ExpertConfig",
    "avoid_classes",
    "edge_bearing",
    "fence_yaw_class",
    "follow_pitch_class",
]


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and set points of the expert (metres, radians, seconds)."""

    altitude_m: float = 1.0
    yaw_kp: float = 0.6
    yaw_kd: float = 0.25
    yaw_ki: float = 0.02
    pitch_lookahead_m: float = 2.5
    edge_margin_m: float = 12.0
    view_range_m: float = 25.0
    wander_hold_s: tuple[float, float] = (2.0, 5.0)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _bearing(s: RobotState, xy: np.ndarray) -> np.ndarray:
    """Bearing (rad, body frame, left positive, in [-pi, pi]) from the robot to points ``xy``
    (..., 2, world metres)."""
    d = xy - s.position[:2]
    a = np.arctan2(d[..., 1], d[..., 0]) - s.yaw
    out: np.ndarray = np.arctan2(np.sin(a), np.cos(a))
    return out


def edge_bearing(world: World, s: RobotState, margin_m: float) -> float | None:
    """Bearing (rad, body frame, left positive) from the robot to the world's centre when it
    is less than ``margin_m`` metres from the world's edge, else None: the expert's turn-back
    rule."""
    x, y = float(s.position[0]), float(s.position[1])
    if bool(world.inside(x, y, margin_m)):
        return None
    return float(_bearing(s, np.array([world.size / 2, world.size / 2])))


def fence_yaw_class(
    world: World, cfg: SimConfig, s: RobotState, margin_m: float, kp: float = ExpertConfig.yaw_kp
) -> int | None:
    """Yaw class (-3..3) that turns the robot back to the world's centre when it is less than
    ``margin_m`` metres from the edge (a survey's geofence: the rate ``kp`` x bearing, in
    classes of ``cfg.robot.yaw_rate_per_class_deg``), else None."""
    err = edge_bearing(world, s, margin_m)
    if err is None:
        return None
    return int(np.clip(round(kp * err / math.radians(cfg.robot.yaw_rate_per_class_deg)), -3, 3))


@dataclass
class Expert:
    """Call ``act(state)`` once per control step; returns (yaw_class, pitch_class)."""

    world: World
    cfg: SimConfig
    rng: np.random.Generator
    ecfg: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        heads = self.world.heads
        coral_heads = heads.xy[~heads.is_rock]
        self.targets = np.concatenate([self.world.patch_xy, coral_heads], axis=0)
        self._prev_err: float | None = None
        self._integral = 0.0
        self._wander_class = 0
        self._wander_until = -1.0

    def _yaw_target(self, s: RobotState) -> float | None:
        """Bearing error (rad) to steer on, or None to wander."""
        back = edge_bearing(self.world, s, self.ecfg.edge_margin_m)
        if back is not None:
            return back
        d = np.hypot(*(self.targets - s.position[:2]).T)
        b = _bearing(s, self.targets)
        half = math.radians(self.cfg.front.hfov_deg) / 2
        seen = (np.abs(b) < half) & (d < self.ecfg.view_range_m) & (d > 2.0)
        if seen.any():
            i = int(np.argmin(np.where(seen, d, np.inf)))
            return float(b[i])
        near = (d > 2.0) & (d < 40.0)
        if near.any():
            i = int(np.argmin(np.where(near, d, np.inf)))
            return float(np.clip(b[i], -0.3, 0.3))  # a gentle turn towards coral out of view
        return None

    def act(self, s: RobotState) -> tuple[int, int]:
        rc = self.cfg.robot
        dt = 1.0 / self.cfg.control_hz
        err = self._yaw_target(s)
        if err is None:
            if s.t >= self._wander_until:
                self._wander_class = int(self.rng.integers(-1, 2))
                self._wander_until = s.t + float(self.rng.uniform(*self.ecfg.wander_hold_s))
            yaw_cls = self._wander_class
            self._prev_err = None
        else:
            de = 0.0 if self._prev_err is None else _wrap(err - self._prev_err) / dt
            self._integral = float(np.clip(self._integral + err * dt, -1.0, 1.0))
            self._prev_err = err
            rate = (
                self.ecfg.yaw_kp * err + self.ecfg.yaw_kd * de + self.ecfg.yaw_ki * self._integral
            )
            yaw_cls = int(np.clip(round(rate / math.radians(rc.yaw_rate_per_class_deg)), -3, 3))
        ahead, need = _climb_needed(self.world, s, self.ecfg)
        pitch_cls = _follow_class(self.cfg, s, ahead, need, self.ecfg)
        max_pitch = 3 * math.radians(rc.pitch_per_class_deg)
        avoid = _avoidance(self.world, s, ahead, need, max_pitch)
        return avoid if avoid is not None else (yaw_cls, pitch_cls)


def _follow_class(
    cfg: SimConfig, s: RobotState, ahead: np.ndarray, need: np.ndarray, ecfg: ExpertConfig
) -> int:
    """Pitch class (-3..3) of the expert's terrain following: clear the highest terrain
    ahead by the altitude set point, staying 1 m below the depth limit."""
    rc = cfg.robot
    angle = np.arctan2(need, np.maximum(ahead, ecfg.pitch_lookahead_m))
    want = float(angle.max())
    max_pitch = 3 * math.radians(rc.pitch_per_class_deg)
    floor = -(s.position[2] + rc.min_depth_m + 1.0)
    if floor < 0:
        want = min(want, math.atan2(-floor, ecfg.pitch_lookahead_m))
    want = float(np.clip(want, -max_pitch, max_pitch))
    return int(np.clip(round(want / math.radians(rc.pitch_per_class_deg)), -3, 3))


def follow_pitch_class(
    world: World,
    cfg: SimConfig,
    s: RobotState,
    ecfg: ExpertConfig = ExpertConfig(),  # noqa: B008
) -> int:
    """The expert's terrain-following pitch class alone (-3..3; a dive where the robot is
    far above the reef). In a policy's run it is the simulator's altitude ceiling
    (``SimConfig.altitude_ceiling_m``)."""
    ahead, need = _climb_needed(world, s, ecfg)
    return _follow_class(cfg, s, ahead, need, ecfg)


def _climb_needed(world: World, s: RobotState, ecfg: ExpertConfig) -> tuple[np.ndarray, np.ndarray]:
    """Ranges ahead (m, 0.3-4 m along the heading) and the climb (m) each needs to clear the
    highest terrain there (over a 0.8 m wide swath) by the altitude set point."""
    ahead = np.linspace(0.3, 4.0, 10)
    lat = np.array([-0.4, 0.0, 0.4])
    cy, sy = math.cos(s.yaw), math.sin(s.yaw)
    ax = s.position[0] + ahead[:, None] * cy - lat[None, :] * sy
    ay = s.position[1] + ahead[:, None] * sy + lat[None, :] * cy
    hz = world.height(ax, ay)
    need: np.ndarray = hz.max(axis=1) + ecfg.altitude_m - s.position[2]
    return ahead, need


def _avoidance(
    world: World, s: RobotState, ahead: np.ndarray, need: np.ndarray, max_pitch: float
) -> tuple[int, int] | None:
    """(yaw, pitch) classes of the expert's avoidance turn (full climb and a full turn to the
    lower side, 0.6 rad either way) when the terrain within 2 m ahead is too steep to climb in
    time (over 0.9 of the steepest pitch), else None."""
    if not (np.arctan2(need[:5], ahead[:5]) > max_pitch * 0.9).any():
        return None
    side = []
    for sgn in (1.0, -1.0):  # left, right
        a = s.yaw + sgn * 0.6
        side.append(
            float(
                world.height(
                    s.position[0] + ahead[:6] * math.cos(a),
                    s.position[1] + ahead[:6] * math.sin(a),
                ).max()
            )
        )
    return (3 if side[0] <= side[1] else -3), 3


def avoid_classes(
    world: World,
    cfg: SimConfig,
    s: RobotState,
    ecfg: ExpertConfig = ExpertConfig(),  # noqa: B008
) -> tuple[int, int] | None:
    """The expert's obstacle avoidance alone: (yaw, pitch) classes turning away from terrain
    ahead too steep to climb in time (a coral head, a rock, the seabed dived at), else None.
    In a policy's run this is the simulator's obstacle shield (``SimConfig.obstacle_shield``)."""
    ahead, need = _climb_needed(world, s, ecfg)
    return _avoidance(world, s, ahead, need, 3 * math.radians(cfg.robot.pitch_per_class_deg))
