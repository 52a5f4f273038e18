"""Missions: random start/goal pairs, spliced waypoint missions along logged paths, random."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pipelines.closedloop.config import MissionConfig
from pipelines.closedloop.errors import MissionError
from pipelines.closedloop.missions import (
    Bounds,
    Trajectory,
    random_goal_missions,
    random_missions,
    splice_missions,
)

B = Bounds(0.0, 120.0, 0.0, 120.0)


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, name: str) -> Trajectory:
    """A circular-arc trajectory sampled every ~7 cm (a swim at 0.41 m/s, 6 Hz)."""
    n = int(abs(a1 - a0) * r / 0.07) + 2
    a = np.linspace(a0, a1, n)
    xy = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])
    yaw = a + np.sign(a1 - a0) * np.pi / 2
    return Trajectory(xy, np.arctan2(np.sin(yaw), np.cos(yaw)), name)


def test_random_goal_pairs_respect_range_and_bounds() -> None:
    mc = MissionConfig(goal_range_m=(15.0, 30.0), margin_m=12.0)
    ms = random_goal_missions(50, B, mc, seed=4)
    inner = B.shrink(12.0)
    for m in ms:
        d = np.hypot(*(m.waypoints[0] - np.asarray(m.start_xy)))
        assert 15.0 <= d <= 30.0
        assert inner.contains(m.waypoints).all() and inner.contains(np.asarray(m.start_xy)).all()
    assert [m.as_dict() for m in ms] == [m.as_dict() for m in random_goal_missions(50, B, mc, 4)]
    assert ms[0].as_dict() != random_goal_missions(1, B, mc, 5)[0].as_dict()


def test_spliced_waypoints_lie_on_logged_paths() -> None:
    trajs = [
        _arc(40, 60, 20, -np.pi, 0.0, "a"),  # lower half circle, ends at (60, 60) heading north
        _arc(80, 60, 20, np.pi, 0.0, "b"),  # starts at (60, 60) heading north, turns right
        _arc(40, 60, 20, 0.0, np.pi, "c"),  # starts at (60, 60) heading north, turns left
    ]
    mc = MissionConfig(n_waypoints=10, spacing_m=8.0, splice_radius_m=2.0, margin_m=0.0)
    ms = splice_missions(trajs, 8, mc, seed=1, bounds=B)
    pts = np.vstack([t.xy for t in trajs])
    tree = cKDTree(pts)
    spliced = 0
    for m in ms:
        assert m.waypoints.shape == (10, 2)
        d, _ = tree.query(m.waypoints)
        assert d.max() < 1e-9  # every waypoint is a logged position
        legs = np.linalg.norm(np.diff(np.vstack([m.start_xy, m.waypoints]), axis=0), axis=1)
        assert legs.max() <= 8.0 + 2.0  # one spacing of path (jumps included), plus a last jump
        spliced += len(m.sources) > 1
    assert spliced > 0  # some missions join two trajectories
    again = splice_missions(trajs, 8, mc, seed=1, bounds=B)
    assert [m.as_dict() for m in ms] == [m.as_dict() for m in again]


def test_splice_fails_clearly_when_paths_are_too_short() -> None:
    with pytest.raises(MissionError, match="spliced missions"):
        splice_missions([_arc(60, 60, 5, 0, 1.0, "short")], 2, MissionConfig(), seed=0)
    with pytest.raises(MissionError, match="no trajectory"):
        splice_missions([], 1, MissionConfig(), seed=0)


def test_random_missions_have_the_configured_legs() -> None:
    mc = MissionConfig(n_waypoints=10, random_leg_m=(5.0, 10.0))
    for m in random_missions(10, B, mc, seed=2):
        legs = np.linalg.norm(np.diff(np.vstack([m.start_xy, m.waypoints]), axis=0), axis=1)
        assert (legs >= 5.0 - 1e-9).all() and (legs <= 10.0 + 1e-9).all()
        assert m.length_m == pytest.approx(legs.sum())
