"""Sensor models with fixed seeded biases and noise, and the robot's live dead reckoning.

Frames and constants follow docs/conventions.md: accelerometer reads specific force
``R_wb^T (a_world - g_world)`` with ``g_world = (0, 0, -g)``; magnetometer reads
``R_wb^T B_world + hard_iron``; pressure is absolute ``101325 + rho g depth``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipelines.sim.config import NoiseConfig, SimConfig
from pipelines.sim.raycast import cast_rays_steep
from pipelines.sim.robot import RobotState, quaternion_wxyz
from pipelines.sim.world import World

__all__ = [
    "B_WORLD",
    "GRAVITY",
    "OnboardOdometry",
    "RHO",
    "SURFACE_PA",
    "SensorSuite",
    "sonar_cone",
]

GRAVITY = 9.80665
RHO = 1025.0
SURFACE_PA = 101325.0
B_WORLD = np.array([0.0, 2.2e-5, -4.2e-5])


def sonar_cone(half_angle_deg: float, rings: int = 4, per_ring: int = 12) -> np.ndarray:
    """Unit directions (body frame) sampling the sonar cone about body -z, rim included."""
    dirs = [np.array([0.0, 0.0, -1.0])]
    a = math.radians(half_angle_deg)
    for k in range(1, rings + 1):
        th = a * k / rings
        for j in range(per_ring):
            ph = 2 * math.pi * (j + 0.5 * (k % 2)) / per_ring
            dirs.append(
                np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), -math.cos(th)])
            )
    return np.array(dirs)


@dataclass
class SensorSuite:
    """The noisy sensors of one run. Biases are drawn once from ``rng``; noise from it too."""

    world: World
    cfg: SimConfig
    rng: np.random.Generator

    def __post_init__(self) -> None:
        n: NoiseConfig = self.cfg.noise
        r = self.rng
        self.gyro_bias = r.normal(0, n.gyro_bias_sigma, 3)
        self.accel_bias = r.normal(0, n.accel_bias_sigma, 3)
        self.pressure_bias = float(r.normal(0, n.pressure_bias_sigma_pa))
        self.hard_iron = r.normal(0, n.hard_iron_sigma_t, 3)
        self.hard_iron_estimate = self.hard_iron + r.normal(0, n.hard_iron_calib_error_t, 3)
        self._cone = sonar_cone(self.cfg.sonar_half_angle_deg)

    def biases(self) -> dict[str, list[float]]:
        """The fixed biases (for the log metadata)."""
        return {
            "gyro_bias_radps": self.gyro_bias.tolist(),
            "accel_bias_mps2": self.accel_bias.tolist(),
            "pressure_bias_pa": [self.pressure_bias],
            "hard_iron_t": self.hard_iron.tolist(),
            "hard_iron_estimate_t": self.hard_iron_estimate.tolist(),
        }

    def imu(
        self, s: RobotState, accel_world: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gyro (rad/s) and accelerometer (m/s^2), body frame; biases random-walk over dt."""
        n = self.cfg.noise
        rate = self.cfg.imu_hz
        self.gyro_bias = self.gyro_bias + self.rng.normal(0, n.gyro_random_walk * math.sqrt(dt), 3)
        self.accel_bias = self.accel_bias + self.rng.normal(
            0, n.accel_random_walk * math.sqrt(dt), 3
        )
        R = s.R_wb
        gyro = s.omega_body() + self.gyro_bias
        gyro = gyro + self.rng.normal(0, n.gyro_noise_density * math.sqrt(rate), 3)
        f = R.T @ (accel_world + np.array([0.0, 0.0, GRAVITY])) + self.accel_bias
        f = f + self.rng.normal(0, n.accel_noise_density * math.sqrt(rate), 3)
        return gyro, f

    def pressure(self, s: RobotState) -> float:
        """Absolute pressure (Pa) at the body origin."""
        depth = -float(s.position[2])
        noise = float(self.rng.normal(0, self.cfg.noise.pressure_noise_pa))
        return SURFACE_PA + RHO * GRAVITY * depth + self.pressure_bias + noise

    def mag(self, s: RobotState) -> np.ndarray:
        """Magnetic field (T), body frame, with the hard-iron offset."""
        m = s.R_wb.T @ B_WORLD + self.hard_iron
        out: np.ndarray = m + self.rng.normal(0, self.cfg.noise.mag_noise_t, 3)
        return out

    def sonar_true(self, s: RobotState) -> float:
        """Noise-free range (m) to the nearest terrain in the cone, ``inf`` beyond max range."""
        dirs = self._cone @ s.R_wb.T
        t = cast_rays_steep(self.world, s.position, dirs, self.cfg.sonar_max_range_m)
        r = float(np.min(t))
        return r if r <= self.cfg.sonar_max_range_m else math.inf

    def sonar(self, s: RobotState) -> float:
        """Measured range (m), ``inf`` when invalid (REP 117)."""
        r = self.sonar_true(s)
        if not math.isfinite(r):
            return math.inf
        n = self.cfg.noise
        r = r + float(self.rng.normal(0, n.sonar_noise_m + n.sonar_noise_frac * r))
        return r if 0.0 < r <= self.cfg.sonar_max_range_m else math.inf


class OnboardOdometry:
    """What the robot estimates live: a complementary filter for pitch (gyro + accelerometer
    tilt) and yaw (gyro + tilt-compensated magnetometer), depth from pressure, and position by
    dead reckoning at the constant commanded speed along the estimated heading. It knows nothing
    of the current. Frame: horizontal origin at the start, ``z = -depth``, absolute heading."""

    def __init__(
        self,
        thrust: float,
        hard_iron_estimate: np.ndarray,
        k_tilt: float = 0.02,
        k_mag: float = 0.02,
    ) -> None:
        self.thrust = thrust
        self.hard_iron = hard_iron_estimate
        self.k_tilt = k_tilt
        self.k_mag = k_mag
        self.x = 0.0
        self.y = 0.0
        self.z = 0.0
        self.pitch = 0.0
        self.yaw: float | None = None
        self._f = np.array([0.0, 0.0, GRAVITY])
        self._m: np.ndarray | None = None

    def on_imu(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        """Propagate with one IMU sample (rad/s, m/s^2 body) over ``dt`` seconds."""
        self._f = 0.9 * self._f + 0.1 * accel
        cp = max(math.cos(self.pitch), 0.2)
        self.pitch += -gyro[1] * dt
        tilt = math.atan2(self._f[0], self._f[2])  # nose up tilts +x towards +g
        self.pitch += self.k_tilt * (tilt - self.pitch)
        if self.yaw is not None:
            self.yaw += gyro[2] / cp * dt
            self._mag_correct()
            self.x += self.thrust * math.cos(self.pitch) * math.cos(self.yaw) * dt
            self.y += self.thrust * math.cos(self.pitch) * math.sin(self.yaw) * dt

    def on_mag(self, m: np.ndarray) -> None:
        """A magnetometer reading (T, body)."""
        self._m = m - self.hard_iron
        if self.yaw is None:
            self.yaw = self._mag_heading()

    def on_depth(self, depth_m: float) -> None:
        self.z = -depth_m

    def _mag_heading(self) -> float:
        assert self._m is not None
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        mx, my, mz = self._m
        # level the reading: Ry(-pitch) @ m
        lx = cp * mx - sp * mz
        return math.atan2(lx, my)  # B_world north: body (Bn sin psi, Bn cos psi)

    def _mag_correct(self) -> None:
        if self._m is None or self.yaw is None:
            return
        err = self._mag_heading() - self.yaw
        err = math.atan2(math.sin(err), math.cos(err))
        self.yaw += self.k_mag * err

    def pose(self) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        """Position (3,) m and quaternion (w, x, y, z) of the estimate."""
        return np.array([self.x, self.y, self.z]), quaternion_wxyz(self.yaw or 0.0, self.pitch)
