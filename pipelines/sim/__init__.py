"""The reef simulator: a seeded coral reef, an Aqua-like swimmer, its sensors, an expert, and
sample ROS 2 MCAP logs with the topics of the lake contract (docs/conventions.md).

Public API
----------
- ``simulate_log(out_dir, *, seed, minutes, preset='calm', policy=None, goals=None,
  config=SimConfig(), run_index=0, world=None, label=False) -> Path``: write one run as an
  MCAP log (``label``: a policy's frames labelled by the expert, at ``label_path(log)``).
- ``swim(world, *, seed, seconds, run_index=0, policy=None, goals=None, config=None, out=None,
  n_previews=0, label=False) -> RunSummary``: the same run, returning its path, collisions,
  frames and (``label``) the expert's labels.
- ``World(params, seed)``, ``World.from_preset(name, seed)``, ``World.from_metadata(md)``;
  ``world.height(x, y)``, ``world.is_coral(x, y)``, ``world.collides(position, radius)``,
  ``world.coral_fraction(position, R_wb, camera)``, ``world.metadata()``, ``world.top_view()``.
- ``SimEnv(world, config)``: ``reset(seed, run_index=0, start=None) -> Observation``,
  ``step(yaw_class, pitch_class, source='policy') -> StepResult`` (one control period;
  ``obs.front`` is the decoded front JPEG, ``obs.state`` the true ``RobotState``, ``events``
  every sensor output of the period), ``env.collisions``.
- ``GoalSequence(waypoints, reach_m)``: the active goal in the body frame.
- ``Expert(world, config, rng).act(state) -> (yaw_class, pitch_class)``: the privileged expert.
- ``PinholeCamera``, ``R_BC``, ``intrinsics(config)``; ``render(world, cam, position, R_wb)``;
  ``cast_rays`` / ``cast_rays_fan`` (a camera's rays, front camera) / ``cast_rays_steep``
  (downward rays) / ``cast_rays_reference`` (slow, fine-step; for tests): heightfield ray casting.
- ``SensorSuite`` (IMU, pressure, sonar, magnetometer models), ``OnboardOdometry``.
- ``RobotState``, ``rotation(yaw, pitch)``, ``quaternion_wxyz(yaw, pitch)``, ``Current``.
- Config: ``SimConfig``, ``CameraConfig``, ``RobotConfig``, ``NoiseConfig``, ``WorldParams``,
  ``PRESETS`` (calm, surge, murky, sandy), ``preset_params(name)``.
- ``write_preview(path, world, run)``: the PNG contact sheet.

Policies follow ``pipelines.policy.Policy`` (image, goal -> yaw and pitch distributions).
"""

from pipelines.sim.camera import R_BC, PinholeCamera, intrinsics
from pipelines.sim.config import (
    PRESETS,
    CameraConfig,
    NoiseConfig,
    RobotConfig,
    SimConfig,
    WorldParams,
    preset_params,
)
from pipelines.sim.env import GoalSequence, Observation, SensorEvent, SimEnv, StepResult
from pipelines.sim.errors import PolicyOutputError, SimError, UnknownPresetError, WorldMetadataError
from pipelines.sim.expert import Expert, ExpertConfig
from pipelines.sim.logwriter import RunSummary, label_path, simulate_log, swim
from pipelines.sim.preview import write_preview
from pipelines.sim.raycast import cast_rays, cast_rays_fan, cast_rays_reference, cast_rays_steep
from pipelines.sim.render import render
from pipelines.sim.robot import Current, RobotState, quaternion_wxyz, rotation
from pipelines.sim.sensors import OnboardOdometry, SensorSuite
from pipelines.sim.world import World

__all__ = [
    "PRESETS",
    "R_BC",
    "CameraConfig",
    "Current",
    "Expert",
    "ExpertConfig",
    "GoalSequence",
    "NoiseConfig",
    "Observation",
    "OnboardOdometry",
    "PinholeCamera",
    "PolicyOutputError",
    "RobotConfig",
    "RobotState",
    "RunSummary",
    "SensorEvent",
    "SensorSuite",
    "SimConfig",
    "SimEnv",
    "SimError",
    "StepResult",
    "UnknownPresetError",
    "World",
    "WorldMetadataError",
    "WorldParams",
    "cast_rays",
    "cast_rays_fan",
    "cast_rays_reference",
    "cast_rays_steep",
    "intrinsics",
    "label_path",
    "preset_params",
    "quaternion_wxyz",
    "render",
    "rotation",
    "simulate_log",
    "swim",
    "write_preview",
]
