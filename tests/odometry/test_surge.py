"""The periodic surge under the speed prior: found in the VO-tracked water-speed residual
(period and amplitude, gaps and outlier pairs allowed, nothing found in still water), and
modelled in the graph, where it bridges a VO outage of several periods that the plain speed
prior drifts through (the prior pulls towards the surge's mean over a partial cycle)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.odometry.config import GraphConfig
from pipelines.odometry.graph import GraphInputs, resolve_speed_prior
from pipelines.odometry.solvers import solve
from pipelines.odometry.surge import fit_surge, surge_basis
from pipelines.odometry.synthetic import simulate_swim, swim_graph_inputs


def _samples(seed: int, n: int = 900) -> tuple[np.ndarray, np.ndarray]:
    """Irregular sample times over 600 s with three gaps of 20-40 s."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 600.0, n))
    gaps = (t > 100) & (t < 130) | (t > 300) & (t < 340) | (t > 480) & (t < 500)
    return t[~gaps], rng.normal(0.0, 0.02, (int((~gaps).sum()), 2))


@settings(max_examples=25, deadline=None)
@given(
    period=st.floats(4.0, 20.0),
    amp=st.floats(0.1, 0.6),
    phase=st.floats(0.0, 2 * np.pi),
    direction=st.floats(-np.pi, np.pi),
    seed=st.integers(0, 1000),
)
def test_fit_finds_the_surges_period_and_amplitude(
    period: float, amp: float, phase: float, direction: float, seed: int
) -> None:
    t, noise = _samples(seed)
    u = np.array([np.cos(direction), np.sin(direction)])
    current = np.array([0.05, -0.03]) + 1e-4 * (t - 300.0)[:, None]  # a slow drift
    res = current + amp * np.sin(2 * np.pi * t / period + phase)[:, None] * u + noise
    res[::97] += 0.8  # pairs whose geometry failed
    fit = fit_surge(t, res)
    assert fit is not None
    assert fit.period_s == pytest.approx(period, rel=2e-3)
    assert fit.amplitude_mps == pytest.approx(amp, rel=0.05)
    assert fit.explained > 0.8
    assert fit.rms_after < 0.04  # the noise (0.028 m/s RMS), the outliers left out
    # the phasor reproduces the sinusoid itself, not only its size
    s = surge_basis(t, fit.period_s) @ np.vstack([fit.a, fit.d])
    truth = amp * np.sin(2 * np.pi * t / period + phase)[:, None] * u
    assert np.sqrt(np.mean(np.sum((s - truth) ** 2, axis=1))) < 0.1 * amp


def _inputs(
    seconds: float, current_amp: float, outage: tuple[float, float] | None
) -> tuple[GraphInputs, np.ndarray]:
    """A synthetic swim (keyframes at 2.5 Hz) in a surge of ``current_amp`` m/s and 12 s, VO
    lost within ``outage`` (s)."""
    s = simulate_swim(seconds, seed=5, current_amp=current_amp, current_period_s=12.0)
    return swim_graph_inputs(s, step=40, outage_s=outage)


def test_still_water_has_no_surge() -> None:
    t, noise = _samples(3)
    fit = fit_surge(t, noise * 3.0)
    assert fit is not None and fit.explained < 0.1
    still, _ = _inputs(120.0, current_amp=0.0, outage=None)
    cfg, found = resolve_speed_prior(still, GraphConfig())
    assert found is None and cfg.surge_period_s is None
    assert cfg.water_speed_sigma_mps == pytest.approx(GraphConfig().water_speed_floor_mps)


def _outage_error(inp: GraphInputs, truth: np.ndarray, cfg: GraphConfig, solver: str) -> float:
    """RMS (m) of the horizontal position error across the outage, after removing the error at
    its start (the drift the outage itself adds)."""
    sol = solve(inp, cfg, solver)  # type: ignore[arg-type]
    e = (sol.p - truth)[:, :2]
    gap = ~inp.vo_ok
    start = int(np.flatnonzero(gap)[0]) - 1
    return float(np.sqrt(np.mean(np.sum((e[gap] - e[start]) ** 2, axis=1))))


@pytest.mark.parametrize("solver", ["batch", "isam2", "fixed-lag"])
def test_the_surge_model_bridges_an_outage_the_speed_prior_drifts_through(solver: str) -> None:
    inp, truth = _inputs(150.0, current_amp=0.3, outage=(60.0, 100.0))
    base = GraphConfig(hard_iron_refine_passes=0, fixed_lag_s=20.0)
    cfg, fit = resolve_speed_prior(inp, base)
    assert fit is not None and cfg.surge_period_s == pytest.approx(12.0, rel=0.01)
    assert fit.amplitude_mps == pytest.approx(0.3, rel=0.1)
    plain, _ = resolve_speed_prior(inp, base.model_copy(update={"surge_model": False}))
    assert plain.surge_period_s is None
    with_surge = _outage_error(inp, truth, cfg, solver)
    without = _outage_error(inp, truth, plain, solver)
    assert with_surge < 0.25 * without
    assert with_surge < 0.1
