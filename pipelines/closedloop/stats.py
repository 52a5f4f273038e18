"""Interval estimates for closed-loop results: Wilson intervals for rates, seeded bootstrap
for means, and paired comparisons (the same seeds and start/goal pairs for both policies)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "Estimate", "bootstrap_mean", "paired_difference", "paired_ratio", "rate_ratio", "wilson",
]  # fmt: skip


@dataclass(frozen=True)
class Estimate:
    """A point estimate with a two-sided interval at ``level``, over ``n`` observations."""

    value: float
    lo: float
    hi: float
    n: int
    level: float = 0.95

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        return f"{self.value:.3g} [{self.lo:.3g}, {self.hi:.3g}]"


def wilson(successes: int, n: int, level: float = 0.95) -> Estimate:
    """Rate ``successes / n`` with its Wilson score interval (scipy's ``binomtest``)."""
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must lie in [0, n={n}]")
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(level, method="wilson")
    return Estimate(successes / n, float(ci.low), float(ci.high), int(n), level)


def rate_ratio(
    events_a: int, exposure_a: float, events_b: int, exposure_b: float, level: float = 0.95
) -> Estimate:
    """Ratio of two Poisson event rates, ``(events_a / exposure_a) / (events_b /
    exposure_b)``, with the exact conditional interval: given the total, ``events_a`` is
    binomial with ``p = r e_a / (r e_a + e_b)``; the Clopper-Pearson interval of ``p`` maps
    to one of ``r``. Exposures in any one unit (minutes, say); ``n`` is the total of events.
    The value is ``inf`` when ``events_b`` is 0; no events at all give ``[0, inf]``."""
    if exposure_a <= 0 or exposure_b <= 0:
        raise ValueError(f"exposures must be positive, got {exposure_a} and {exposure_b}")
    if events_a < 0 or events_b < 0:
        raise ValueError(f"event counts must not be negative, got {events_a} and {events_b}")
    n = int(events_a) + int(events_b)
    k = exposure_b / exposure_a

    def odds(p: float) -> float:
        return float("inf") if p >= 1.0 else p / (1.0 - p) * k

    if n == 0:
        return Estimate(float("nan"), 0.0, float("inf"), 0, level)
    ci = stats.binomtest(int(events_a), n).proportion_ci(level, method="exact")
    value = odds(events_a / n)
    return Estimate(value, odds(float(ci.low)), odds(float(ci.high)), n, level)


def _percentile_ci(boot: np.ndarray, level: float) -> tuple[float, float]:
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(boot, [a, 1.0 - a])
    return float(lo), float(hi)


def _check(x: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 0 or not np.isfinite(a).all():
        raise ValueError(f"{name} must be a non-empty array of finite numbers")
    return a


def bootstrap_mean(
    x: np.ndarray, *, seed: int, n_boot: int = 4000, level: float = 0.95
) -> Estimate:
    """Mean of ``x`` with a percentile bootstrap interval (``n_boot`` seeded resamples)."""
    a = _check(x, "x")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(n_boot, a.size))
    lo, hi = _percentile_ci(a[idx].mean(axis=1), level)
    return Estimate(float(a.mean()), lo, hi, int(a.size), level)


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _check(a, "a"), _check(b, "b")
    if x.shape != y.shape:
        raise ValueError(f"paired arrays differ in length: {x.size} vs {y.size}")
    return x, y


def paired_difference(
    a: np.ndarray, b: np.ndarray, *, seed: int, n_boot: int = 4000, level: float = 0.95
) -> Estimate:
    """Mean of ``a - b`` over pairs (the same episode setups), pairs resampled together."""
    x, y = _paired(a, b)
    return bootstrap_mean(x - y, seed=seed, n_boot=n_boot, level=level)


def paired_ratio(
    a: np.ndarray, b: np.ndarray, *, seed: int, n_boot: int = 4000, level: float = 0.95
) -> Estimate:
    """``mean(a) / mean(b)`` with pairs resampled together (e.g. coral visible gc / direct).

    Resamples where ``mean(b)`` is 0 are left out of the interval; the ratio is ``inf`` when
    ``b`` sums to 0 and ``a`` does not.
    """
    x, y = _paired(a, b)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    num, den = x[idx].mean(axis=1), y[idx].mean(axis=1)
    ok = den > 0
    value = float(x.mean() / y.mean()) if y.mean() > 0 else (np.inf if x.mean() > 0 else np.nan)
    if not ok.any():
        return Estimate(value, np.nan, np.nan, int(x.size), level)
    lo, hi = _percentile_ci(num[ok] / den[ok], level)
    return Estimate(value, lo, hi, int(x.size), level)
