"""Wilson intervals, seeded bootstrap and paired comparisons."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.closedloop.stats import (
    bootstrap_mean,
    paired_difference,
    paired_ratio,
    rate_ratio,
    wilson,
)


@given(st.integers(1, 200), st.data())
def test_wilson_matches_the_formula(n: int, data: st.DataObject) -> None:
    k = data.draw(st.integers(0, n))
    e = wilson(k, n)
    z = 1.959963984540054
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert e.lo == pytest.approx(max(0.0, c - h), abs=1e-9)
    assert e.hi == pytest.approx(min(1.0, c + h), abs=1e-9)
    assert e.lo <= e.value <= e.hi


def test_bootstrap_seeded_and_covering() -> None:
    x = np.random.default_rng(0).normal(3.0, 1.0, 40)
    a, b = bootstrap_mean(x, seed=1), bootstrap_mean(x, seed=1)
    assert a == b
    assert a.lo < x.mean() < a.hi
    assert bootstrap_mean(x, seed=2) != a
    # the interval is about +-1.96 standard errors wide
    se = x.std(ddof=1) / math.sqrt(x.size)
    assert (a.hi - a.lo) == pytest.approx(2 * 1.96 * se, rel=0.2)


def test_paired_comparisons() -> None:
    rng = np.random.default_rng(3)
    base = rng.uniform(10, 100, 30)
    gc = 1.5 * base + rng.normal(0, 1, 30)
    r = paired_ratio(gc, base, seed=0)
    assert 1.4 < r.lo < r.value < r.hi < 1.6
    d = paired_difference(gc, base, seed=0)
    assert d.lo > 0
    same = paired_ratio(base, base, seed=0)
    assert same.value == same.lo == same.hi == pytest.approx(1.0)
    with pytest.raises(ValueError, match="differ in length"):
        paired_ratio(gc, base[:-1], seed=0)


def test_diversity_measures() -> None:
    from pipelines.closedloop.diversity import circular_spread, histogram_entropy

    same = np.full(100, 0.7)
    spread = np.linspace(-np.pi, np.pi, 1600, endpoint=False)
    assert circular_spread(same) == pytest.approx(0.0, abs=1e-12)
    assert circular_spread(spread) == pytest.approx(1.0, abs=1e-9)
    assert histogram_entropy(same) == 0.0
    assert histogram_entropy(spread, bins=16) == pytest.approx(math.log(16))
    # wrapping: angles either side of +-pi are close, not opposite
    assert circular_spread(np.array([np.pi - 0.01, -np.pi + 0.01])) < 1e-3


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 40), st.integers(1, 40), st.floats(1.0, 500.0), st.floats(1.0, 500.0))
def test_rate_ratio_swaps_to_its_inverse(a: int, b: int, ea: float, eb: float) -> None:
    """Swapping the two arms inverts the ratio and its interval; the interval holds the value."""
    r, s = rate_ratio(a, ea, b, eb), rate_ratio(b, eb, a, ea)
    assert r.lo <= r.value <= r.hi and r.n == a + b
    assert np.isclose(r.value * s.value, 1.0) or (a == 0 and np.isinf(s.value))
    assert np.isclose(r.lo * s.hi, 1.0) or (r.lo == 0 and np.isinf(s.hi))


def test_rate_ratio_known_values() -> None:
    """26 events in 60 min vs 6 in 10: ratio 0.72, exact interval [0.29, 2.15]; equal rates
    with many events give an interval tight about 1; no events say nothing."""
    r = rate_ratio(26, 60.0, 6, 10.0)
    assert r.value == pytest.approx(26 / 60 / 0.6)
    assert (round(r.lo, 2), round(r.hi, 2)) == (0.29, 2.15)
    big = rate_ratio(1000, 100.0, 1000, 100.0)
    assert big.value == 1.0 and 0.9 < big.lo < 1.0 < big.hi < 1.1
    none = rate_ratio(0, 5.0, 0, 5.0)
    assert none.lo == 0.0 and np.isinf(none.hi)
    with pytest.raises(ValueError, match="exposures"):
        rate_ratio(1, 0.0, 1, 1.0)
