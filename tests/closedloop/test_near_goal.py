"""A goal inside the turning circle: the yaw's action rules (the rounded mean against the mean
of the likeliest mode, ``action="mode"``) and the goal floor (``GoalClipPolicy``'s
``min_range_m``), as numbers and closed loop in Reef."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipelines.closedloop.config import EpisodeConfig
from pipelines.closedloop.episode import mode_class, run_episode
from pipelines.closedloop.missions import Mission
from pipelines.closedloop.policies import GoalClipPolicy
from pipelines.closedloop.reef import ReefEnv
from pipelines.policy import ACTION_CLASSES, one_hot
from tests.closedloop.conftest import SMALL

_probs = arrays(np.float64, 7, elements=st.floats(0.0, 1.0)).filter(lambda q: q.sum() > 1e-3)


def test_mode_class_takes_the_larger_peak_not_the_average() -> None:
    bimodal = 0.55 * one_hot(3) + 0.45 * one_hot(0)  # turn hard, or hold the course
    assert round(float(bimodal @ ACTION_CLASSES)) == 2  # the mean: a turn neither intends
    assert mode_class(bimodal) == 3
    assert mode_class(0.45 * one_hot(3) + 0.55 * one_hot(0)) == 0
    peak = np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.5, 0.3])  # one peak: its mean
    assert mode_class(peak) == round(float(peak @ ACTION_CLASSES)) == 2
    assert mode_class(np.full(7, 1 / 7)) == -2  # a tie: the first argmax (-3) and its neighbour
    with pytest.raises(ValueError, match="7 finite"):
        mode_class(np.zeros(7))
    with pytest.raises(ValueError, match="7 finite"):
        mode_class(np.ones(6))


@given(_probs)
def test_mode_class_stays_in_the_peak_and_mirrors(q: np.ndarray) -> None:
    c = mode_class(q)
    i = int(np.argmax(q)) - 3
    assert -3 <= c <= 3 and abs(c - i) <= 1  # within the argmax's window
    if np.sum(q == q.max()) == 1:  # a unique peak: mirroring the distribution mirrors the class
        m = q[::-1]
        w = m[max(0, 2 - i) : min(7, 5 - i)]  # the mirrored window's weights
        mean = float(w @ ACTION_CLASSES[max(0, 2 - i) : min(7, 5 - i)]) / float(w.sum())
        if abs(abs(mean) - np.floor(abs(mean)) - 0.5) > 1e-9:  # not a rounding tie
            assert mode_class(m) == -c


class _GoalOrCourse:
    """Half its mass on turning hard toward the goal (the sign of its bearing), the rest on
    holding the course (0.3) and on a slight turn away (0.2): the mean is a gentle turn."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(goal, dtype=np.float64)
        toward = 3 if g[1] >= 0 else -3
        yaw = 0.5 * one_hot(toward) + 0.3 * one_hot(0) + 0.2 * one_hot(-toward // 3)
        return yaw, one_hot(0)


@pytest.mark.parametrize(("action", "reason"), [("mean", "time_limit"), ("mode", "reached")])
def test_a_goal_inside_the_turning_circle(world: object, action: str, reason: str) -> None:
    """A goal 2.5 m abeam: the mean's class 1 (2.9 m turning radius) circles it without ever
    coming within 2 m; the mode's class 3 (1.0 m) swings past it."""
    reef = ReefEnv(world=world, sim_config=SMALL, config=EpisodeConfig(), render_images=False)
    m = Mission("abeam", "pair", (60.0, 60.0), 0.0, np.array([[60.0, 62.5]]))
    r = run_episode(reef, _GoalOrCourse(), m, seed=0, action=action)
    assert r.end_reason == reason
    assert np.min(r.trace["dist"]) > 2.0 if reason == "time_limit" else r.reached


class _FadingPull:
    """A goal's pull that fades with its range, as a cartesian goal's does in the network:
    the share of the hard turn toward the goal is range / 7 m (at most 1), the rest holds the
    course. At 2.5 m abeam the mean is class 1 (2.9 m turning radius); at 4 m class 2."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(goal, dtype=np.float64)
        w = min(1.0, float(np.hypot(g[0], g[1])) / 7.0)
        yaw = w * one_hot(3 if g[1] >= 0 else -3) + (1.0 - w) * one_hot(0)
        return yaw, one_hot(0)


@pytest.mark.parametrize(("floor", "reason"), [(None, "time_limit"), (4.0, "reached")])
def test_a_goal_floor_keeps_a_fading_pull(world: object, floor: float | None, reason: str) -> None:
    """Shown at 4 m along its bearing, the goal abeam pulls the robot into a turn tight enough
    to reach it; as it is, the robot circles it."""
    reef = ReefEnv(world=world, sim_config=SMALL, config=EpisodeConfig(), render_images=False)
    m = Mission("abeam", "pair", (60.0, 60.0), 0.0, np.array([[60.0, 62.5]]))
    policy = _FadingPull() if floor is None else GoalClipPolicy(_FadingPull(), None, floor)
    r = run_episode(reef, policy, m, seed=0)
    assert r.end_reason == reason
    assert np.min(r.trace["dist"]) > 2.0 if reason == "time_limit" else r.reached
