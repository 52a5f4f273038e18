"""Hard-iron refinement (heading.py): known answers on exact attitudes and through the graph."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.odometry.config import GraphConfig
from pipelines.odometry.graph import GraphInputs
from pipelines.odometry.heading import has_magnetometer, refine_hard_iron
from pipelines.odometry.solvers import solve
from pipelines.odometry.synthetic import B_WORLD, simulate_swim, swim_graph_inputs

SWIM = simulate_swim(120.0, seed=5)
IDX = np.arange(0, len(SWIM.t), 20)


def _yaw(r: np.ndarray) -> np.ndarray:
    return np.arctan2(r[:, 1, 0], r[:, 0, 0])


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(-1.5e-6, 1.5e-6), min_size=3, max_size=3))
def test_exact_attitudes_give_back_the_offset(off: list[float]) -> None:
    """With the true attitudes and bias, the fit is the offset the field carries."""
    r = SWIM.r_wb[IDX]
    mag = np.einsum("nji,j->ni", r, B_WORLD) + np.asarray(off)
    fit = refine_hard_iron(SWIM.t[IDX], r, np.zeros((len(IDX), 3)), mag, B_WORLD, GraphConfig())
    assert np.allclose(fit.delta_t, off, atol=2e-8)
    assert fit.n_used == len(IDX)
    assert np.all(fit.sigma_t > 0) and np.all(fit.sigma_t < 3e-7)  # 2.4 uT / sqrt(600) and the yaw


def test_a_yaw_offset_and_drift_the_gyro_allows_stay_out_of_the_offset() -> None:
    """Attitudes off by a constant yaw and a slow drift (an initial heading error and a
    yaw-rate bias error) leave the offset alone: the yaw corrections take them."""
    off = np.array([4e-7, -6e-7, 2e-7])
    t = SWIM.t[IDX]
    wrong = 0.03 + 2e-4 * t  # rad: 1.7 deg plus 0.7 deg per minute
    rz = np.zeros((len(IDX), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = (
        np.cos(wrong), -np.sin(wrong), np.sin(wrong), np.cos(wrong),
    )  # fmt: skip
    rz[:, 2, 2] = 1.0
    r = SWIM.r_wb[IDX]
    mag = np.einsum("nji,j->ni", r, B_WORLD) + off
    fit = refine_hard_iron(t, rz @ r, np.zeros((len(IDX), 3)), mag, B_WORLD, GraphConfig())
    assert np.allclose(fit.delta_t, off, atol=5e-8)


def _inputs(cal_error: np.ndarray) -> GraphInputs:
    return swim_graph_inputs(SWIM, mag_offset=cal_error)[0]


def test_the_solve_refines_a_miscalibrated_hard_iron() -> None:
    cal_error = np.array([-7e-7, 5e-7, 1e-7])
    inp = _inputs(cal_error)
    truth_yaw = _yaw(SWIM.r_wb[IDX])
    cfg = GraphConfig()
    off = solve(inp, cfg.model_copy(update={"hard_iron_refine_passes": 0}), "batch")
    on = solve(inp, cfg, "batch")

    def rms_deg(r: np.ndarray) -> float:
        d = np.angle(np.exp(1j * (_yaw(r) - truth_yaw)))
        return float(np.degrees(np.sqrt(np.mean(d**2))))

    assert off.n_solves == 1 and np.all(off.hard_iron_correction_t == 0)
    assert on.n_solves >= 2
    # the correction is subtracted from the field: it undoes the calibration error
    assert np.linalg.norm(on.hard_iron_correction_t[:2] + cal_error[:2]) < 1.5e-7
    assert rms_deg(on.r) < 0.5 * rms_deg(off.r)
    assert np.all(np.isfinite(on.sigma_p))


def test_no_magnetometer_means_no_refinement() -> None:
    inp = _inputs(np.zeros(3))
    none = dataclasses.replace(inp, mag=np.full_like(inp.mag, np.nan))
    assert not has_magnetometer(none.mag)
    with pytest.raises(ValueError, match="magnetometer rows"):
        refine_hard_iron(none.t, inp.init_r, np.zeros((none.n, 3)), none.mag, B_WORLD,
                         GraphConfig())  # fmt: skip
    sol = solve(none, GraphConfig(), "batch")
    assert sol.n_solves == 1 and np.all(sol.hard_iron_correction_t == 0)


def test_without_marginals_the_means_stand_and_the_sigmas_are_nan() -> None:
    """The stage's first pass skips the sigmas (a second pass follows): the solve is the same."""
    inp = _inputs(np.array([-7e-7, 5e-7, 1e-7]))
    full = solve(inp, GraphConfig(), "batch")
    means = solve(inp, GraphConfig(), "batch", marginals=False)
    assert means.n_solves == full.n_solves >= 2
    assert np.allclose(means.p, full.p, atol=1e-9) and np.allclose(means.r, full.r, atol=1e-12)
    assert np.all(np.isfinite(full.sigma_p)) and np.all(np.isnan(means.sigma_p))
