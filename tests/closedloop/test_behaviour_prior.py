"""The behaviour prior (``BehaviourPriorPolicy``): the gc's distributions times the bc's raised
to a weight, as numbers (a product of experts), and the config's checks (the CLI's errors are in
``test_closedloop_cli.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipelines.closedloop.config import ClosedLoopConfig
from pipelines.closedloop.errors import PolicyError
from pipelines.closedloop.policies import BehaviourPriorPolicy
from pipelines.policy import ACTION_CLASSES, one_hot

_probs = arrays(np.float64, 7, elements=st.floats(1e-3, 1.0)).map(lambda q: q / q.sum())


class _Fixed:
    """Returns fixed distributions and keeps the goals it was shown."""

    def __init__(self, yaw: np.ndarray, pitch: np.ndarray) -> None:
        self.yaw, self.pitch = yaw, pitch
        self.goals: list[np.ndarray | None] = []
        self.resets = 0

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        self.goals.append(goal)
        return self.yaw.copy(), self.pitch.copy()

    def reset(self) -> None:
        self.resets += 1


_IMG = np.zeros((4, 4, 3), np.uint8)


@given(_probs, _probs, st.floats(0.0, 3.0))
def test_product_of_experts_is_a_distribution_proportional_to_p_times_q_to_the_w(
    p: np.ndarray, q: np.ndarray, w: float
) -> None:
    pol = BehaviourPriorPolicy(_Fixed(p, p), _Fixed(q, q), w)
    yaw, pitch = pol.predict(_IMG, np.array([5.0, 0.0]))
    expect = p * q**w / np.sum(p * q**w)
    assert np.isclose(yaw.sum(), 1.0) and np.all(yaw >= 0)
    assert np.allclose(yaw, expect, atol=1e-9) and np.allclose(pitch, expect, atol=1e-9)


@given(_probs, st.floats(0.0, 3.0))
def test_an_unsure_behaviour_or_weight_0_leaves_the_gc_as_it_is(p: np.ndarray, w: float) -> None:
    uniform = np.full(7, 1 / 7)
    yaw, _ = BehaviourPriorPolicy(_Fixed(p, p), _Fixed(uniform, uniform), w).predict(_IMG, None)
    assert np.allclose(yaw, p)
    q = np.roll(p, 2)
    yaw0, _ = BehaviourPriorPolicy(_Fixed(p, p), _Fixed(q, q), 0.0).predict(_IMG, None)
    assert np.allclose(yaw0, p)


def test_a_sure_behaviour_bends_the_goal_seeker_and_the_goal_is_the_gcs_alone() -> None:
    gc = _Fixed(0.6 * one_hot(0) + 0.2 * one_hot(1) + 0.2 * one_hot(-1), one_hot(0))
    coral_left = 0.7 * one_hot(2) + 0.2 * one_hot(1) + 0.1 * one_hot(0)
    bc = _Fixed(coral_left, 0.5 * one_hot(1) + 0.5 * one_hot(0))
    pol = BehaviourPriorPolicy(gc, bc, 1.0, heads=("yaw",))
    goal = np.array([10.0, 0.0])
    yaw, pitch = pol.predict(_IMG, goal)
    assert float(yaw @ ACTION_CLASSES) > float(gc.yaw @ ACTION_CLASSES)  # toward the coral
    assert yaw[-1 + 3] < 1e-6  # a turn away from both is ruled out
    assert np.array_equal(pitch, gc.pitch)  # pitch not combined
    assert gc.goals[-1] is goal and bc.goals[-1] is None
    pol.reset()
    assert gc.resets == bc.resets == 1


def test_bad_weights_and_heads_are_named() -> None:
    p = _Fixed(one_hot(0), one_hot(0))
    with pytest.raises(PolicyError, match="behaviour weight"):
        BehaviourPriorPolicy(p, p, -1.0)
    with pytest.raises(PolicyError, match="behaviour weight"):
        BehaviourPriorPolicy(p, p, float("nan"))
    with pytest.raises(PolicyError, match="heads"):
        BehaviourPriorPolicy(p, p, 1.0, heads=("roll",))


def test_config_names_the_behaviour_run_and_checks_the_weight() -> None:
    cfg = ClosedLoopConfig(behaviour_run="runs/bc", behaviour_weight=0.5, behaviour_heads=("yaw",))
    assert cfg.behaviour_heads == ("yaw",)
    with pytest.raises(ValueError):
        ClosedLoopConfig(behaviour_weight=-0.1)
    with pytest.raises(ValueError):
        ClosedLoopConfig(behaviour_heads=("roll",))  # type: ignore[arg-type]
