"""The swimmer's motion for closed-loop episodes: constant thrust along body +x, first-order
responses of yaw rate and pitch to the class targets, roll 0 (the simulator's robot model and
parameters, docs/conventions.md). World frame x east, y north, z up; yaw anticlockwise from
east; positive pitch = nose up. Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["RobotParams", "RobotState", "rotation_wb", "step_robot"]


@dataclass(frozen=True)
class RobotParams:
    """Thrust m/s, per-class yaw rate (rad/s) and pitch (rad), time constants s, current m/s."""

    thrust_mps: float = 0.41
    yaw_rate_per_class: float = math.radians(8.0)
    pitch_per_class: float = math.radians(10.0)
    yaw_tau_s: float = 0.6
    pitch_tau_s: float = 0.8
    min_depth_m: float = 0.5
    current_xy: tuple[float, float] = (0.0, 0.0)
    max_substep_s: float = 0.02


@dataclass(frozen=True)
class RobotState:
    """Pose (x, y, z m; yaw, pitch rad) and yaw rate (rad/s) at time ``t_s``."""

    x: float
    y: float
    z: float
    yaw: float
    pitch: float = 0.0
    yaw_rate: float = 0.0
    t_s: float = 0.0

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


def rotation_wb(yaw: float, pitch: float) -> np.ndarray:
    """Body (FLU) to world rotation for heading ``yaw`` and nose-up ``pitch``, roll 0."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])  # nose up about body +y
    out: np.ndarray = rz @ ry
    return out


def step_robot(
    state: RobotState, yaw_class: int, pitch_class: int, dt_s: float, params: RobotParams
) -> RobotState:
    """Advance ``dt_s`` seconds holding the action classes (exact first-order responses in
    substeps of at most ``max_substep_s``; positions by the midpoint rule)."""
    n = max(1, math.ceil(dt_s / params.max_substep_s - 1e-9))
    h = dt_s / n
    r_t = yaw_class * params.yaw_rate_per_class
    p_t = pitch_class * params.pitch_per_class
    ay = 1.0 - math.exp(-h / params.yaw_tau_s)
    ap = 1.0 - math.exp(-h / params.pitch_tau_s)
    x, y, z, yaw, pitch, rate = state.x, state.y, state.z, state.yaw, state.pitch, state.yaw_rate
    cx, cy = params.current_xy
    for _ in range(n):
        rate0, pitch0 = rate, pitch
        rate += (r_t - rate) * ay
        pitch += (p_t - pitch) * ap
        yaw_mid = yaw + 0.5 * h * (rate0 + rate) * 0.5
        pitch_mid = 0.5 * (pitch0 + pitch)
        yaw += 0.5 * h * (rate0 + rate)
        v = params.thrust_mps
        x += h * (v * math.cos(pitch_mid) * math.cos(yaw_mid) + cx)
        y += h * (v * math.cos(pitch_mid) * math.sin(yaw_mid) + cy)
        z = min(z + h * v * math.sin(pitch_mid), -params.min_depth_m)
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    return replace(state, x=x, y=y, z=z, yaw=yaw, pitch=pitch, yaw_rate=rate, t_s=state.t_s + dt_s)
