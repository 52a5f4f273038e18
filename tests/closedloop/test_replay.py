"""Replay: nearest logged frame in position and heading, out-of-support steps, and agreement
with Reef on the same policy and start."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from pipelines.closedloop import REPLAY_ID
from pipelines.closedloop.config import EpisodeConfig, ReplayConfig
from pipelines.closedloop.episode import run_episode
from pipelines.closedloop.lake_io import read_replay_data
from pipelines.closedloop.missions import Mission
from pipelines.closedloop.policies import DirectPolicy
from pipelines.closedloop.replay import ReplayBackend, ReplayEnv
from tests.closedloop.conftest import SMALL, BrightSidePolicy

pytestmark = pytest.mark.slow


def _env(root: Any, **kw: Any) -> ReplayEnv:
    return ReplayEnv(
        lake_root=root, replay=ReplayConfig(pose_source="ground_truth", **kw),
        config=EpisodeConfig(coral_stride=6), sim_config=SMALL,
    )  # fmt: skip


def test_nearest_frame_by_position_and_heading(logged_lake: dict[str, Any]) -> None:
    data = read_replay_data(logged_lake["root"], pose_source="ground_truth")
    assert len(data.images) == logged_lake["n"]
    b = ReplayBackend(data, ReplayConfig(pos_tol_m=0.5, yaw_tol_deg=20.0))
    for i in (0, 37, len(data.images) - 1):
        assert b.nearest(data.xy[i], float(data.yaw[i])) == i
        # 0.3 m off and 10 degrees off still finds a frame near it
        j = b.nearest(data.xy[i] + 0.3, float(data.yaw[i]) + np.deg2rad(10))
        assert j is not None and np.hypot(*(data.xy[j] - data.xy[i] - 0.3)) <= 0.5
        # facing backwards, or 2 m to the side, is out of support
        assert b.nearest(data.xy[i], float(data.yaw[i]) + np.pi) is None
    far = data.xy.mean(axis=0) + np.array([0.0, 30.0])
    assert b.nearest(far, 0.0) is None


def test_depth_matched_only_with_a_depth_tolerance(logged_lake: dict[str, Any]) -> None:
    data = read_replay_data(logged_lake["root"], pose_source="ground_truth")
    i = 37
    xy, yaw, z = data.xy[i], float(data.yaw[i]), float(data.z[i])
    plain = ReplayBackend(data, ReplayConfig(pos_tol_m=0.5, yaw_tol_deg=20.0))
    deep = ReplayBackend(data, ReplayConfig(pos_tol_m=0.5, yaw_tol_deg=20.0, z_tol_m=0.4))
    assert plain.nearest(xy, yaw, z - 2.0) == i  # depth ignored
    assert deep.nearest(xy, yaw, z) == i
    j = deep.nearest(xy, yaw, z - 0.3)
    assert j is not None and abs(float(data.z[j]) - (z - 0.3)) <= 0.4
    assert deep.nearest(xy, yaw, z - 2.0) is None  # 2 m deeper than any frame here
    assert deep.nearest(xy, yaw) == i  # no depth given: not matched


def test_replay_agrees_with_reef_in_support(logged_lake: dict[str, Any]) -> None:
    """The logged run was Reef with this policy and start: Replay reaches the same waypoints,
    stays in support, and sees the same coral at the same poses."""
    env = _env(logged_lake["root"])
    reef_info = logged_lake["info"]
    r = run_episode(env, BrightSidePolicy(), logged_lake["mission"], seed=0)
    assert r.out_of_support == 0
    assert r.waypoints_reached == reef_info["waypoints_reached"] == 3
    assert r.end_reason == reef_info["end_reason"] == "reached"
    data = env.backend.data  # type: ignore[attr-defined]
    assert r.time_s == pytest.approx(reef_info["t_s"])
    xy = np.column_stack([r.trace["x"], r.trace["y"]])
    np.testing.assert_allclose(xy[:-1], data.xy, atol=1e-6)  # the same path (+ the last step)
    assert np.isfinite(r.trace["coral"]).all() and r.coral_visible > 0


def test_out_of_support_is_counted_and_ends_the_episode(logged_lake: dict[str, Any]) -> None:
    env = gym.make(
        REPLAY_ID, lake_root=logged_lake["root"], replay=ReplayConfig(pose_source="ground_truth"),
        sim_config=SMALL,
    )  # fmt: skip
    m = logged_lake["mission"]
    back = Mission(
        "b", "pair", m.start_xy, m.start_yaw, np.array([[m.start_xy[0] - 20, m.start_xy[1]]])
    )
    r = run_episode(env.unwrapped, DirectPolicy(), back, seed=0)  # type: ignore[arg-type]
    assert r.end_reason == "out_of_support" and r.out_of_support == 1
    assert r.time_s < 10.0 and not r.reached


def test_replay_from_smoothed_samples(logged_lake: dict[str, Any]) -> None:
    data = read_replay_data(logged_lake["root"], pose_source="samples")
    assert len(data.images) == logged_lake["n"]
    env = ReplayEnv(data=data, coral=False, sim_config=SMALL)
    r = run_episode(env, BrightSidePolicy(), logged_lake["mission"], seed=0)
    assert r.waypoints_reached == 3 and np.isnan(r.trace["coral"]).all()
