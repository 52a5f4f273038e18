"""Gyro integration for the VO's rotation prior: the trapezoid between samples, and the rate
allowed to jump at command times (the simulator's pitch rate does; so would any actuator faster
than the IMU's sample interval)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipelines.odometry.prepare import gyro_rotation
from pipelines.odometry.run import command_changes
from storage import Lake

DT = 0.01  # 100 Hz IMU


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(a.T @ b).as_rotvec())))


def _piecewise(jumps: np.ndarray, levels: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A rate (n, 3) constant between ``jumps``, sampled as a left limit at a jump's time."""
    return levels[np.searchsorted(jumps, t, side="left")]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_rate_jumping_at_commands_integrates_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 2.0, DT)
    # 6 Hz commands: some fall between samples, some on one (every 0.5 s); 2/3 s (between
    # samples) and 1 s (on one) always, inside every [t0, t1] drawn below
    commands = np.arange(1, 12) / 6.0
    jumps = np.unique(np.r_[4 / 6, 1.0, rng.choice(commands, size=3, replace=False)])
    levels = rng.normal(0, 0.3, (len(jumps) + 1, 3))
    gyro = _piecewise(jumps, levels, t)
    t0, t1 = rng.uniform(0.05, 0.6), rng.uniform(1.3, 1.9)
    # the truth: a constant rotation vector per piece, composed in time order
    edges = np.r_[t0, jumps[(jumps > t0) & (jumps < t1)], t1]
    truth = Rotation.identity()
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        truth = truth * Rotation.from_rotvec(
            levels[np.searchsorted(jumps, 0.5 * (a + b))] * (b - a)
        )
    exact = gyro_rotation(t, gyro, t0, t1, jumps)
    assert _angle_deg(exact, truth.as_matrix()) < 1e-9
    # the trapezoid spreads each jump over its sample interval (or the interval after a sample
    # at the jump's time, which reads the rate before it)
    assert _angle_deg(gyro_rotation(t, gyro, t0, t1), truth.as_matrix()) > 1e-4


def test_without_jumps_it_is_the_trapezoid() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0, DT)
    gyro = np.cumsum(rng.normal(0, 0.05, (len(t), 3)), axis=0)
    a = gyro_rotation(t, gyro, 0.123, 0.877)
    for jumps in (None, np.zeros(0), np.array([0.05, 0.95])):  # none inside (t0, t1)
        assert np.array_equal(gyro_rotation(t, gyro, 0.123, 0.877, jumps), a)
    # a constant rate: any integrator is exact
    w = np.tile([0.1, -0.2, 0.3], (len(t), 1))
    r = gyro_rotation(t, w, 0.2, 0.7, np.array([0.4]))
    assert _angle_deg(r, Rotation.from_rotvec(w[0] * 0.5).as_matrix()) < 1e-9


def test_command_changes_are_read_from_the_actions_table(tmp_path: Path) -> None:
    lake = Lake(tmp_path)
    assert command_changes(lake, "log1", 0) is None  # no actions: the trapezoid alone
    t0 = 1_767_312_000_000_000_000
    t_ns = t0 + np.arange(8) * 166_666_667
    yaw = np.array([0, 0, 1, 1, 1, -1, -1, -1], np.int8)
    pitch = np.array([0, 0, 0, 2, 2, 2, 2, 0], np.int8)
    rows = {"log_id": "log1", "t_ns": t_ns, "yaw_class": yaw, "pitch_class": pitch,
            "source": "expert"}  # fmt: skip
    with lake.transaction() as tx:
        tx.write("actions", "log1", pl.DataFrame(rows).reverse())  # stored order is not assumed
    out = command_changes(lake, "log1", t0)
    assert out is not None
    np.testing.assert_allclose(out, (t_ns[[2, 3, 5, 7]] - t0) * 1e-9)
