"""Configuration of the simulator: world parameters and presets, robot, sensors, cameras.

Units: metres, seconds, radians (angles named ``*_deg`` are degrees), pascal, tesla.
"""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipelines.sim.errors import UnknownPresetError

__all__ = [
    "CameraConfig",
    "NoiseConfig",
    "PRESETS",
    "RobotConfig",
    "SimConfig",
    "WorldParams",
    "preset_params",
]

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class WorldParams(BaseModel):
    """Everything needed to rebuild a world (with its seed)."""

    model_config = _FROZEN

    preset: str = "calm"
    size_m: float = Field(default=120.0, ge=100.0, le=400.0, description="square side, metres")
    cell_m: float = Field(default=0.1, gt=0.01, le=0.25, description="heightfield cell, metres")
    base_depth_m: float = Field(default=12.0, gt=3.0, description="mean seafloor depth, metres")
    dune_amp_m: float = Field(default=0.5, ge=0.0)
    n_patches: int = Field(default=45, ge=1, description="coral patches")
    patch_radius_m: tuple[float, float] = (3.0, 9.0)
    coral_height_m: float = Field(default=0.8, gt=0.0)
    n_heads: int = Field(default=70, ge=0, description="coral heads and rocks (obstacles)")
    head_height_m: tuple[float, float] = (1.2, 2.6)
    head_radius_m: tuple[float, float] = (0.6, 1.6)
    rock_fraction: float = Field(
        default=0.35, ge=0.0, le=1.0, description="heads that are bare rock"
    )
    patch_cluster: float = Field(
        0.0, ge=0.0, le=1.0, description="0: patches spread; 1: crowded in one corner region"
    )
    visibility_m: float = Field(
        default=10.0, gt=0.5, description="attenuation length of green light"
    )
    water_bgr: tuple[float, float, float] = (0.55, 0.42, 0.12)
    current_mean_mps: float = Field(default=0.0, ge=0.0, description="steady current, m/s")
    current_amp_mps: float = Field(
        default=0.0, ge=0.0, description="oscillating surge amplitude, m/s"
    )
    current_period_s: float = Field(default=9.0, gt=0.5)

    def to_metadata(self, seed: int) -> dict[str, str]:
        """The ``nav2goal.world`` MCAP metadata record (strings; JSON for structured)."""
        return {
            "preset": self.preset,
            "seed": str(seed),
            "params_json": json.dumps(self.model_dump(mode="json"), sort_keys=True),
        }


PRESETS: dict[str, dict[str, Any]] = {
    "calm": {},
    "surge": {"current_amp_mps": 0.41, "current_mean_mps": 0.06, "visibility_m": 8.0},
    "murky": {"visibility_m": 3.0, "water_bgr": (0.42, 0.45, 0.25)},
    "sandy": {"n_patches": 14, "n_heads": 25, "patch_cluster": 0.8, "patch_radius_m": (2.5, 6.0)},
}


def preset_params(name: str, **overrides: Any) -> WorldParams:
    """World parameters of a named preset (``calm``, ``surge``, ``murky``, ``sandy``)."""
    if name not in PRESETS:
        raise UnknownPresetError(name, sorted(PRESETS))
    return WorldParams(preset=name, **{**PRESETS[name], **overrides})


class CameraConfig(BaseModel):
    """A pinhole camera: square pixels, principal point at the image centre, no distortion."""

    model_config = _FROZEN

    width: int = Field(default=160, ge=32, le=640)
    height: int = Field(default=120, ge=24, le=480)
    hfov_deg: float = Field(default=80.0, gt=10.0, lt=150.0, description="horizontal field of view")
    jpeg_quality: int = Field(default=90, ge=10, le=100)
    max_range_m: float = Field(default=25.0, gt=1.0, description="rays beyond this see open water")


class RobotConfig(BaseModel):
    """The swimmer: constant thrust, first-order yaw-rate and pitch response."""

    model_config = _FROZEN

    thrust_mps: float = Field(default=0.41, gt=0.0, description="forward water speed, body +x")
    yaw_rate_per_class_deg: float = Field(
        default=8.0, gt=0.0, description="target yaw rate per class"
    )
    pitch_per_class_deg: float = Field(default=10.0, gt=0.0, description="target pitch per class")
    yaw_tau_s: float = Field(default=0.6, gt=0.0, description="yaw-rate time constant")
    pitch_tau_s: float = Field(default=0.8, gt=0.0, description="pitch time constant")
    radius_m: float = Field(
        default=0.25, gt=0.0, description="collision radius about the body origin"
    )
    min_depth_m: float = Field(default=0.5, ge=0.0, description="the robot cannot rise above this")


class NoiseConfig(BaseModel):
    """Sensor noise (1-sigma) and the scales of the fixed seeded biases."""

    model_config = _FROZEN

    gyro_noise_density: float = 3e-4  # rad/s/sqrt(Hz)
    gyro_bias_sigma: float = 4e-3  # rad/s
    gyro_random_walk: float = 2e-5  # rad/s^2/sqrt(Hz)
    accel_noise_density: float = 2e-3  # m/s^2/sqrt(Hz)
    accel_bias_sigma: float = 0.04  # m/s^2
    accel_random_walk: float = 2e-4  # m/s^3/sqrt(Hz)
    pressure_noise_pa: float = 30.0
    pressure_bias_sigma_pa: float = 60.0
    sonar_noise_m: float = 0.02
    sonar_noise_frac: float = 0.01
    mag_noise_t: float = 2e-7
    hard_iron_sigma_t: float = 3e-6
    hard_iron_calib_error_t: float = 3e-7  # what the onboard calibration gets wrong
    image_noise: float = 1.5  # pixel noise, 8-bit levels


class SimConfig(BaseModel):
    """Everything about a run except the world: robot, sensors, rates, cameras."""

    model_config = _FROZEN

    robot: RobotConfig = RobotConfig()
    noise: NoiseConfig = NoiseConfig()
    front: CameraConfig = CameraConfig()
    down: CameraConfig = CameraConfig()
    control_hz: float = Field(default=6.0, gt=0.0)
    down_hz: float = Field(default=15.0, gt=0.0)
    imu_hz: float = Field(default=100.0, gt=0.0)
    pressure_hz: float = Field(default=10.0, gt=0.0)
    sonar_hz: float = Field(default=10.0, gt=0.0)
    mag_hz: float = Field(default=20.0, gt=0.0)
    gt_hz: float = Field(default=100.0, gt=0.0)
    odom_hz: float = Field(default=10.0, gt=0.0)
    camera_info_hz: float = Field(default=1.0, gt=0.0)
    sonar_half_angle_deg: float = Field(default=30.0, gt=0.0, lt=80.0)
    sonar_max_range_m: float = Field(default=10.0, gt=0.5)
    render_down: bool = True
    render_front: bool = True
    goal_reach_m: float = Field(default=2.0, gt=0.0, description="a goal within this is reached")
    goal_pose: Literal["ground_truth", "onboard"] = Field(
        default="ground_truth",
        description="pose that turns world goals into body goals: true, or the live odometry",
    )
    max_substep_s: float = Field(default=0.01, gt=0.0, le=0.05)
    fence_margin_m: float | None = Field(
        default=None,
        gt=0.0,
        description="a policy's run: closer than this to the world's edge the expert's "
        "turn-back rule steers the yaw (logged with source 'expert'), a survey's geofence",
    )
    altitude_ceiling_m: float | None = Field(
        default=None,
        gt=0.0,
        description="a policy's run: higher than this above the terrain below (m) the expert's "
        "terrain following steers the pitch (logged with source 'expert'), a survey's altitude "
        "envelope",
    )
    obstacle_shield: bool = Field(
        default=False,
        description="a policy's run: where terrain ahead is too steep to climb in time (a coral "
        "head, a rock, the seabed dived at) the expert's avoidance turn steers yaw and pitch (logged with "
        "source 'expert'), as a safety pilot would",
    )

    @model_validator(mode="after")
    def _check(self) -> SimConfig:
        if self.max_substep_s > 1.0 / self.imu_hz + 1e-12:
            raise ValueError(
                f"max_substep_s={self.max_substep_s} must not exceed 1/imu_hz={1 / self.imu_hz}"
            )
        return self
