"""The swimmer's kinematics: constant thrust along body +x, first-order yaw rate and pitch,
roll held at 0, plus the water current. World frame ENU, body FLU.

Attitude is yaw ``psi`` (anticlockwise from east) then pitch ``theta`` (nose up positive):
``R_wb = Rz(psi) @ Ry(-theta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pipelines.sim.config import RobotConfig, WorldParams

__all__ = ["Current", "RobotState", "rotation", "quaternion_wxyz", "step_robot"]


def rotation(yaw: float, pitch: float) -> np.ndarray:
    """Body-to-world rotation for yaw (rad, anticlockwise) and pitch (rad, nose up), roll 0."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    # Rz(yaw) @ Ry(-pitch)
    return np.array([[cy * cp, -sy, -cy * sp], [sy * cp, cy, -sy * sp], [sp, 0.0, cp]])


def quaternion_wxyz(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of ``rotation(yaw, pitch)``."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(-pitch / 2), math.sin(-pitch / 2)
    # qz(yaw) * qy(-pitch)
    return (cy * cp, -sy * sp, cy * sp, sy * cp)


@dataclass(frozen=True)
class Current:
    """Horizontal water current: a steady part plus an oscillating surge, uniform in space."""

    mean: np.ndarray  # (2,) m/s
    amp: np.ndarray  # (2,) m/s, direction and magnitude of the surge
    period_s: float
    phase: float

    @classmethod
    def from_params(cls, p: WorldParams, rng: np.random.Generator) -> Current:
        a_mean, a_surge = rng.uniform(0, 2 * math.pi, 2)
        return cls(
            mean=p.current_mean_mps * np.array([math.cos(a_mean), math.sin(a_mean)]),
            amp=p.current_amp_mps * np.array([math.cos(a_surge), math.sin(a_surge)]),
            period_s=p.current_period_s,
            phase=float(rng.uniform(0, 2 * math.pi)),
        )

    def velocity(self, t: float) -> np.ndarray:
        """Current (3,) m/s, world frame, at time ``t`` seconds."""
        w = 2 * math.pi / self.period_s
        v = self.mean + self.amp * math.sin(w * t + self.phase)
        return np.array([v[0], v[1], 0.0])

    def acceleration(self, t: float) -> np.ndarray:
        """Time derivative of the current (3,) m/s^2."""
        w = 2 * math.pi / self.period_s
        a = self.amp * w * math.cos(w * t + self.phase)
        return np.array([a[0], a[1], 0.0])


@dataclass(frozen=True)
class RobotState:
    """True state: position (3,) m world, yaw and pitch (rad), yaw rate (rad/s),
    pitch rate (rad/s), time (s since the start)."""

    t: float
    position: np.ndarray
    yaw: float
    pitch: float
    yaw_rate: float
    pitch_rate: float

    @property
    def R_wb(self) -> np.ndarray:
        return rotation(self.yaw, self.pitch)

    def omega_body(self) -> np.ndarray:
        """Angular velocity (3,) rad/s in the body frame."""
        sp, cp = math.sin(self.pitch), math.cos(self.pitch)
        return np.array([self.yaw_rate * sp, -self.pitch_rate, self.yaw_rate * cp])

    def water_velocity(self, thrust: float) -> np.ndarray:
        """Velocity through the water (3,) m/s, world frame."""
        cp = math.cos(self.pitch)
        return thrust * np.array(
            [cp * math.cos(self.yaw), cp * math.sin(self.yaw), math.sin(self.pitch)]
        )

    def water_acceleration(self, thrust: float) -> np.ndarray:
        """Time derivative of ``water_velocity`` (3,) m/s^2 (world)."""
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        r, q = self.yaw_rate, self.pitch_rate
        return thrust * np.array([-sp * q * cy - cp * sy * r, -sp * q * sy + cp * cy * r, cp * q])


def step_robot(
    s: RobotState,
    dt: float,
    yaw_class: int,
    pitch_class: int,
    cfg: RobotConfig,
    current: Current,
) -> RobotState:
    """Advance the state by ``dt`` seconds under the commanded classes (exact first-order
    responses; midpoint position update). Collisions are handled by the caller."""
    r_target = math.radians(cfg.yaw_rate_per_class_deg) * yaw_class
    p_target = math.radians(cfg.pitch_per_class_deg) * pitch_class
    ay = math.exp(-dt / cfg.yaw_tau_s)
    ap = math.exp(-dt / cfg.pitch_tau_s)
    r1 = r_target + (s.yaw_rate - r_target) * ay
    # yaw integrates the first-order rate exactly
    yaw1 = s.yaw + r_target * dt + (s.yaw_rate - r_target) * cfg.yaw_tau_s * (1 - ay)
    pitch1 = p_target + (s.pitch - p_target) * ap
    q1 = (p_target - pitch1) / cfg.pitch_tau_s
    mid = replace(s, yaw=0.5 * (s.yaw + yaw1), pitch=0.5 * (s.pitch + pitch1), t=s.t + 0.5 * dt)
    v = mid.water_velocity(cfg.thrust_mps) + current.velocity(mid.t)
    yaw1 = math.atan2(math.sin(yaw1), math.cos(yaw1))
    return RobotState(s.t + dt, s.position + v * dt, yaw1, pitch1, r1, q1)
