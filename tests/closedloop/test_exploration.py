"""The paper's uncertainty-guided exploration: entropy gate, mixing, held exploration actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipelines.closedloop.config import ExplorationConfig, validated
from pipelines.closedloop.errors import ConfigError
from pipelines.closedloop.exploration import ExploringPolicy, entropy, gate_weight, mix
from pipelines.closedloop.policies import DirectPolicy
from pipelines.policy import one_hot

probs = arrays(np.float64, 7, elements=st.floats(0.0, 1.0)).filter(lambda a: a.sum() > 1e-3)


class FixedPolicy:
    def __init__(self, yaw: np.ndarray) -> None:
        self.yaw = yaw / yaw.sum()

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return self.yaw, one_hot(1)


IMG = np.zeros((8, 8, 3), np.uint8)


@given(probs)
def test_entropy_bounds(p: np.ndarray) -> None:
    h = entropy(p)
    assert -1e-12 <= h <= math.log(7) + 1e-12


def test_entropy_known_values() -> None:
    assert entropy(np.ones(7)) == pytest.approx(math.log(7))
    assert entropy(one_hot(-2)) == 0.0
    assert entropy(np.array([0.5, 0.5, 0, 0, 0, 0, 0])) == pytest.approx(math.log(2))


@given(st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.1, 3.0))
def test_gate_monotone_in_entropy(h1: float, h2: float, b: float) -> None:
    lo, hi = sorted((h1, h2))
    assert 0.0 <= gate_weight(lo, b) <= gate_weight(hi, b) <= 1.0
    assert gate_weight(0.0, b) == 0.0
    assert gate_weight(b, b) == pytest.approx(1.0 - math.exp(-0.5))


@given(probs, st.integers(-3, 3), st.floats(0.0, 1.0))
def test_mix_is_the_papers_convex_combination(p: np.ndarray, c: int, w: float) -> None:
    out = mix(p, one_hot(c), w)
    assert out.sum() == pytest.approx(1.0)
    expected = (1 - w) * p / p.sum()
    expected[c + 3] += w
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_certain_policy_is_not_changed() -> None:
    wrapped = ExploringPolicy(DirectPolicy(), ExplorationConfig(), control_hz=6.0)
    for _ in range(50):
        yaw, pitch = wrapped.predict(IMG, np.array([5.0, 5.0]))
        np.testing.assert_array_equal(yaw, DirectPolicy().predict(IMG, np.array([5.0, 5.0]))[0])
    assert all(s.weight == 0.0 for s in wrapped.history)


def test_uncertain_policy_holds_exploration_for_t_expl() -> None:
    cfg = ExplorationConfig(t_lo_s=1.0, t_hi_s=2.0, bandwidth_nats=1.0, seed=5)
    hz = 10.0
    wrapped = ExploringPolicy(FixedPolicy(np.ones(7)), cfg, control_hz=hz)
    outs = [wrapped.predict(IMG, None) for _ in range(2000)]
    w = 1 - math.exp(-0.5 * math.log(7) ** 2)
    for (yaw, pitch), step in zip(outs, wrapped.history, strict=True):
        expected = (1 - w) * np.ones(7) / 7
        expected[step.expl_class + 3] += w
        np.testing.assert_allclose(yaw, expected, atol=1e-12)
        np.testing.assert_array_equal(pitch, one_hot(1))  # pitch passes through
    starts = [i for i, s in enumerate(wrapped.history) if s.resampled]
    holds = np.diff(starts) / hz
    assert holds.min() >= 1.0 - 1e-9 and holds.max() <= 2.0 + 0.1 + 1e-9
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        assert len({s.expl_class for s in wrapped.history[a:b]}) == 1  # held
    # the exploration classes follow p_expl (0.04 for class 0, 0.16 for the others)
    cls = np.array([wrapped.history[i].expl_class for i in starts])
    freq = np.bincount(cls + 3, minlength=7) / len(cls)
    np.testing.assert_allclose(freq, cfg.p_expl, atol=0.06)


def test_same_seed_same_sequence_and_reset() -> None:
    cfg = ExplorationConfig(seed=11)
    a = ExploringPolicy(FixedPolicy(np.ones(7)), cfg, 6.0)
    b = ExploringPolicy(FixedPolicy(np.ones(7)), cfg, 6.0)
    ya = [a.predict(IMG, None)[0] for _ in range(200)]
    yb = [b.predict(IMG, None)[0] for _ in range(200)]
    np.testing.assert_array_equal(np.array(ya), np.array(yb))
    a.reset()
    np.testing.assert_array_equal(np.array([a.predict(IMG, None)[0] for _ in range(200)]), ya)
    a.reset(12)
    assert not np.array_equal(np.array([a.predict(IMG, None)[0] for _ in range(200)]), ya)


@pytest.mark.parametrize(
    ("field", "value"),
    [("p_expl", (0.5, 0.5, 0.5, 0, 0, 0, 0)), ("t_hi_s", 0.5), ("bandwidth_nats", 0.0)],
)
def test_config_errors_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field if field != "t_hi_s" else "t_hi_s"):
        validated(ExplorationConfig, {field: value}, "exploration")


def test_branch_draw_takes_exploration_with_probability_w() -> None:
    """``draw="branch"``: one-hot exploration action with probability w, else the policy's
    distribution, so a sample of it follows the paper's mixture; the source says which."""
    base = np.array([1.0, 2.0, 4.0, 8.0, 4.0, 2.0, 1.0])
    cfg = ExplorationConfig(seed=3, draw="branch", bandwidth_nats=1.5)
    wrapped = ExploringPolicy(FixedPolicy(base), cfg, control_hz=6.0)
    outs = [wrapped.predict(IMG, None)[0] for _ in range(4000)]
    w = gate_weight(entropy(base), 1.5)
    expl = np.array([s.source == "exploration" for s in wrapped.history])
    assert abs(expl.mean() - w) < 0.03
    for yaw, s in zip(outs, wrapped.history, strict=True):
        if s.source == "exploration":
            np.testing.assert_array_equal(yaw, one_hot(s.expl_class))
        else:
            np.testing.assert_allclose(yaw, base / base.sum())
    # the marginal of a sample of the returned distribution is the mixture
    rng = np.random.default_rng(0)
    drawn = np.array([rng.choice(7, p=y) for y in outs])
    mixed = np.mean([mix(base, one_hot(s.expl_class), w) for s in wrapped.history], axis=0)
    np.testing.assert_allclose(np.bincount(drawn, minlength=7) / len(drawn), mixed, atol=0.03)
