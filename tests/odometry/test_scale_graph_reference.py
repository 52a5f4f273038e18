"""The sonar scale's second pass (scale.graph_referenced_scales): the factor graph's fused scale
judges the unit ratios and which sonar estimates are valid; the paper's mean runs over those."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.odometry.config import ScaleConfig
from pipelines.odometry.scale import (
    bridge_outages,
    graph_referenced_scales,
    keyframe_ratio_stats,
    smooth_vo_scales,
)
from pipelines.odometry.vo import VOKeyframes
from tests.odometry.conftest import line_keyframes

CFG = ScaleConfig()


def _log(n: int, seed: int) -> tuple[VOKeyframes, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    base = rng.uniform(0.05, 0.2, n)
    tracked = np.r_[False, np.ones(n, bool)]
    return line_keyframes(base, tracked, seed=seed), tracked, np.r_[np.nan, 1.0 / base]


def _graph(s_true: np.ndarray, level: float, seed: int) -> np.ndarray:
    """A graph's scale: off by a level that wanders slowly (up to ``level``, log), as the
    solved poses' is (its links are within 0.2 % of the truth at the median, 2 % at p99)."""
    rng = np.random.default_rng(seed)
    k = np.arange(len(s_true))
    return s_true * np.exp(
        level * np.sin(k / 7.0 + rng.uniform(0, 6)) + rng.normal(0, 1e-3, len(k))
    )


def _first_pass(kf: VOKeyframes, raw: np.ndarray) -> np.ndarray:
    """The pipeline's first pass over given raw estimates (vo_scales' smoothing)."""
    rho, sig = keyframe_ratio_stats(kf, CFG.min_shared_tracks)
    rho, sig = bridge_outages(kf, rho, sig, CFG.min_shared_tracks, CFG.bridge_max_sigma)
    return smooth_vo_scales(raw, rho, sig, kf.tracked, CFG)


def test_a_wrong_unit_ratio_takes_the_graphs() -> None:
    """Pair 30's points 10 % too far (its two links off by +-10 %): the first pass carries
    every neighbour's estimate into pair 30 10 % off; the graph's ratios mend both links."""
    kf, tracked, s_true = _log(60, 4)
    kf.points[30] = kf.points[30] * 1.1
    rng = np.random.default_rng(1)
    raw = np.where(tracked, s_true * rng.normal(1, 0.01, len(s_true)), np.nan)
    first = _first_pass(kf, raw)
    graph = _graph(s_true, 0.01, 1)
    second = graph_referenced_scales(kf, raw, first, graph, CFG)
    assert abs(first[30] / s_true[30] - 1) > 0.05
    err = np.abs(second[tracked] / s_true[tracked] - 1)
    assert err.max() < 0.03


def test_spoiled_estimates_outvoting_the_clean_ones_are_dropped() -> None:
    """The first 44 of a linked run's 80 estimates 25 % too high (the sonar on a rock that
    carries no VO point): the first pass takes their level for the whole run; judged against
    a graph within 2 % of the truth they are invalid readings, and the clean ones stand."""
    kf, tracked, s_true = _log(80, 7)
    rng = np.random.default_rng(2)
    raw = np.where(tracked, s_true * rng.normal(1, 0.01, len(s_true)), np.nan)
    raw[1:45] *= 1.25
    first = _first_pass(kf, raw)
    second = graph_referenced_scales(kf, raw, first, _graph(s_true, 0.02, 2), CFG)
    assert np.all(np.abs(first[tracked] / s_true[tracked] - 1) > 0.05)
    assert np.max(np.abs(second[tracked] / s_true[tracked] - 1)) < 0.02


def test_where_the_graph_is_locally_wrong_the_sonar_scale_stands_elsewhere() -> None:
    """The graph 30-50 % off at keyframes 20-22 (a VO direction its robust factor let go).
    Their links disagree with the VO's and take the graph's, so the error passes into those
    three keyframes (what the eighteen logs show: seed 10's 780-786); the median reference
    ignores it, and every other keyframe keeps the first pass's scale."""
    kf, tracked, s_true = _log(60, 9)
    rng = np.random.default_rng(3)
    raw = np.where(tracked, s_true * rng.normal(1, 0.01, len(s_true)), np.nan)
    first = _first_pass(kf, raw)
    graph = _graph(s_true, 0.01, 3)
    graph[[20, 21, 22]] *= np.array([1.5, 0.7, 1.4])
    second = graph_referenced_scales(kf, raw, first, graph, CFG)
    rest = tracked & ~np.isin(np.arange(len(tracked)), [20, 21, 22])
    assert np.allclose(second[rest], first[rest], rtol=0.01)


@settings(max_examples=25, deadline=None)
@given(c=st.floats(0.01, 100.0), seed=st.integers(0, 10_000))
def test_the_second_pass_keeps_the_units(c: float, seed: int) -> None:
    """Scaling every estimate (sonar, first pass, graph) by c scales the result by c: the
    pass has no unit of its own; NaN exactly where the VO did not track."""
    kf, tracked, s_true = _log(40, seed % 50)
    rng = np.random.default_rng(seed)
    raw = np.where(tracked, s_true * rng.normal(1, 0.03, len(s_true)), np.nan)
    first = _first_pass(kf, raw)
    graph = _graph(s_true, 0.02, seed)
    a = graph_referenced_scales(kf, raw, first, graph, CFG)
    b = graph_referenced_scales(kf, c * raw, c * first, c * graph, CFG)
    assert np.array_equal(np.isfinite(a), tracked)
    assert np.allclose(b[tracked], c * a[tracked], rtol=1e-9)


def test_exact_estimates_give_the_truth() -> None:
    kf, tracked, s_true = _log(40, 11)
    raw = np.where(tracked, s_true, np.nan)
    first = _first_pass(kf, raw)
    second = graph_referenced_scales(kf, raw, first, _graph(s_true, 0.02, 0), CFG)
    assert np.allclose(second[tracked], s_true[tracked], rtol=1e-9)
