"""Sensor models have the right means; the robot's live odometry drifts under surge."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipelines.sim import (
    OnboardOdometry,
    RobotState,
    SimConfig,
    SimEnv,
    World,
    quaternion_wxyz,
    rotation,
)
from pipelines.sim.sensors import GRAVITY, RHO, SURFACE_PA, SensorSuite


def _state(yaw: float = 0.3, pitch: float = 0.0, z: float = -10.0) -> RobotState:
    return RobotState(0.0, np.array([50.0, 50.0, z]), yaw, pitch, 0.0, 0.0)


def _suite(world: World, seed: int = 1) -> SensorSuite:
    return SensorSuite(world, SimConfig(), np.random.default_rng(seed))


@given(st.floats(-math.pi, math.pi), st.floats(-0.6, 0.6))
def test_quaternion_matches_rotation(yaw: float, pitch: float) -> None:
    w, x, y, z = quaternion_wxyz(yaw, pitch)
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(R, rotation(yaw, pitch), atol=1e-12)
    # nose up: the body x axis points up
    assert np.sign(rotation(yaw, pitch)[2, 0]) == np.sign(pitch) or abs(pitch) < 1e-12


def test_accelerometer_at_rest_reads_plus_g(calm_world: World) -> None:
    s = _suite(calm_world)
    for pitch in (0.0, 0.4):
        f = np.mean([s.imu(_state(pitch=pitch), np.zeros(3), 0.01)[1] for _ in range(400)], 0)
        expect = GRAVITY * np.array([math.sin(pitch), 0.0, math.cos(pitch)])
        assert np.allclose(f, expect, atol=0.15), (pitch, f)
        g = np.mean([s.imu(_state(pitch=pitch), np.zeros(3), 0.01)[0] for _ in range(400)], 0)
        assert np.all(np.abs(g) < 0.02)  # only bias at rest


@pytest.mark.parametrize("depth", [2.0, 10.0, 30.0])
def test_pressure_is_absolute(calm_world: World, depth: float) -> None:
    s = _suite(calm_world)
    p = np.mean([s.pressure(_state(z=-depth)) for _ in range(200)])
    assert p == pytest.approx(SURFACE_PA + RHO * GRAVITY * depth, abs=250.0)


def test_magnetometer_rotates_with_heading(calm_world: World) -> None:
    s = _suite(calm_world)
    odo = OnboardOdometry(0.41, s.hard_iron_estimate)
    for yaw in (-2.5, -1.0, 0.0, 0.7, 2.0, 3.0):
        odo.yaw = None
        odo.on_mag(np.mean([s.mag(_state(yaw=yaw)) for _ in range(50)], 0))
        assert odo.yaw is not None
        err = math.atan2(math.sin(odo.yaw - yaw), math.cos(odo.yaw - yaw))
        assert abs(err) < math.radians(3), (yaw, odo.yaw)


def test_sonar_range_over_flat_ground(calm_world: World) -> None:
    s = _suite(calm_world)
    st_ = _state(z=float(calm_world.height(50.0, 50.0)) + 2.0)
    r = s.sonar_true(st_)
    assert 1.5 < r <= 2.05  # nearest terrain in the cone, at most straight down
    high = _state(z=float(calm_world.height(50.0, 50.0)) + 20.0)
    assert math.isinf(s.sonar(high))


def _odom_error(world: World, config: SimConfig, seconds: float) -> float:
    env = SimEnv(world, config)
    env.reset(5, start=(60.0, 60.0, 4.0, 0.5))
    gt0 = od0 = None
    err = 0.0
    for _ in range(int(seconds * config.control_hz)):
        res = env.step(0, 0, "exploration")
        gt = [e for e in res.events if e.kind == "ground_truth"]
        od = [e for e in res.events if e.kind == "odom"]
        if od:
            p_gt = gt[-1].data["position"]
            p_od = od[-1].data["position"]
            if gt0 is None:
                gt0, od0 = p_gt, p_od
            err = float(np.hypot(*((p_gt - gt0)[:2] - (p_od - od0)[:2])))
    return err


def test_onboard_odometry_drifts_under_surge(
    calm_world: World, surge_world: World, blind_config: SimConfig
) -> None:
    calm = _odom_error(calm_world, blind_config, 60.0)
    surge = _odom_error(surge_world, blind_config, 60.0)
    assert calm < 1.5, calm
    assert surge > 2.0 and surge > 3 * calm, (calm, surge)
