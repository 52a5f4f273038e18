"""Twin tests with known answers for each factor, the solvers and the sonar scale."""

from __future__ import annotations

import json

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.odometry.config import GraphConfig, ScaleConfig
from pipelines.odometry.geometry import triad
from pipelines.odometry.graph import (
    GraphInputs,
    fast_water_speed_rms,
    imu_params,
    preintegrate,
    water_speed_sigma,
)
from pipelines.odometry.run import _find_hard_iron
from pipelines.odometry.scale import keyframe_scales, scale_estimate, sonar_at
from pipelines.odometry.solvers import solve
from pipelines.odometry.synthetic import B_WORLD, simulate_swim, swim_graph_inputs


def test_preintegration_noiseless_reproduces_truth() -> None:
    s = simulate_swim(5.0, seed=1, noise=False)
    pim = preintegrate(imu_params(GraphConfig()), s.t, s.gyro, s.accel, 0.0, 4.0)
    nav = pim.predict(gtsam.NavState(gtsam.Pose3(gtsam.Rot3(s.r_wb[0]), s.p[0]), s.v[0]),
                      gtsam.imuBias.ConstantBias())  # fmt: skip
    assert np.allclose(nav.pose().translation(), s.p[400], atol=2e-3)
    assert np.allclose(nav.pose().rotation().matrix(), s.r_wb[400], atol=1e-6)


def test_mag_attitude_factor_zero_at_truth_and_sensitive_to_heading() -> None:
    r = gtsam.Rot3.Ypr(0.7, 0.05, -0.02)
    m_body = r.matrix().T @ B_WORLD
    f = gtsam.AttitudeFactorPose3(X(0), gtsam.Unit3(B_WORLD), gtsam.noiseModel.Isotropic.Sigma(2, 0.01), gtsam.Unit3(m_body))  # fmt: skip
    assert np.allclose(f.evaluateError(gtsam.Pose3(r, np.zeros(3))), 0, atol=1e-9)
    wrong = gtsam.Rot3.Ypr(0.8, 0.05, -0.02)
    assert np.linalg.norm(f.evaluateError(gtsam.Pose3(wrong, np.zeros(3)))) > 0.03


def test_depth_factor_constrains_z_only() -> None:
    f = gtsam.GPSFactor(X(0), np.array([0, 0, -3.0]), gtsam.noiseModel.Diagonal.Sigmas(np.array([1e4, 1e4, 0.02])))  # fmt: skip
    e = f.evaluateError(gtsam.Pose3(gtsam.Rot3(), np.array([5.0, -2.0, -3.1])))
    assert e[2] == pytest.approx(-0.1) or e[2] == pytest.approx(0.1)


def test_triad_recovers_attitude() -> None:
    r = gtsam.Rot3.Ypr(-2.0, 0.1, 0.03).matrix()
    est = triad((r.T @ np.array([0, 0, 9.8]))[None], (r.T @ B_WORLD)[None], B_WORLD)[0]
    assert np.allclose(est, r, atol=1e-9)


def test_scale_flat_ground_nearest_vs_paper() -> None:
    rng = np.random.default_rng(0)
    h, units_per_m = 1.5, 4.0
    uv = rng.uniform(-1, 1, (4000, 2))
    pts = np.c_[uv * h, np.full(4000, h)] * units_per_m  # flat ground, camera frame
    cfg = ScaleConfig(estimator="paper")
    s_paper = scale_estimate(pts, h, cfg)
    s_near = scale_estimate(pts, h, ScaleConfig(estimator="nearest", nearest_percentile=1))
    assert s_paper / units_per_m == pytest.approx(1.079, abs=0.01)  # the cone-mean bias
    assert s_near / units_per_m == pytest.approx(1.0, abs=0.01)
    assert np.isnan(scale_estimate(pts, float("inf"), cfg))


def test_sonar_at_interpolates_between_bracketing_readings_only() -> None:
    st = np.array([0.0, 0.1, 0.2, 1.0])
    sr = np.array([1.0, 2.0, 4.0, 8.0])
    out = sonar_at(np.array([0.05, 0.15, 0.21, 0.6, 1.05, 2.0]), st, sr, 0.15)
    assert out[0] == pytest.approx(1.5) and out[1] == pytest.approx(3.0)
    assert out[2] == pytest.approx(4.0)  # nearest: the next reading is 0.79 s away
    assert np.isnan(out[3]) and out[4] == pytest.approx(8.0) and np.isnan(out[5])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.2, 9.0), min_size=2, max_size=30),
    st.floats(0.0, 1.0),
)
def test_sonar_at_stays_within_its_readings(ranges: list[float], frac: float) -> None:
    t = np.arange(len(ranges)) * 0.1
    r = np.asarray(ranges)
    tq = np.array([frac * t[-1]])
    out = sonar_at(tq, t, r, 0.15)[0]
    j = int(np.clip(np.searchsorted(t, tq[0]), 1, len(t) - 1))
    assert min(r[j - 1], r[j]) - 1e-9 <= out <= max(r[j - 1], r[j]) + 1e-9


def test_keyframe_scales_only_where_tracked() -> None:
    h = 2.0
    g = np.stack(np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21)), -1).reshape(-1, 2)
    pts = np.c_[g * h, np.full(len(g), h)] * 5.0  # 5 units per metre
    out = keyframe_scales([pts, pts, pts], np.array([False, True, True]), np.array([h, h, np.inf]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(5.0) and np.isnan(out[2])


def test_hard_iron_comes_from_the_calibration_never_the_true_offset() -> None:
    meta = {
        "nav2goal.robot": {
            "biases_json": json.dumps({"hard_iron_t": [1.0, 2.0, 3.0],
                                       "hard_iron_estimate_t": [1.1, 2.1, 2.9]}),
        }
    }  # fmt: skip
    assert np.allclose(_find_hard_iron(meta), [1.1, 2.1, 2.9])
    del_est = {"nav2goal.robot": {"biases_json": json.dumps({"hard_iron_t": [1.0, 2.0, 3.0]})}}
    assert _find_hard_iron(del_est) is None


def _inputs(seconds: float, gap: bool, current_amp: float = 0.3) -> tuple[GraphInputs, np.ndarray]:
    s = simulate_swim(seconds, seed=3, current_amp=current_amp)
    return swim_graph_inputs(s, outage_s=(20.0, 40.0) if gap else None)


@pytest.mark.parametrize("solver", ["batch", "isam2", "fixed-lag"])
def test_solvers_recover_trajectory_and_sigmas_grow_in_outage(solver: str) -> None:
    inp, truth = _inputs(60.0, gap=True)
    # the field is calibrated exactly: the hard-iron refinement (test_heading.py) is left to
    # the batch solve, so that the incremental solvers run once
    passes = 2 if solver == "batch" else 0
    cfg = GraphConfig(fixed_lag_s=10.0, hard_iron_refine_passes=passes)
    sol = solve(inp, cfg, solver)  # type: ignore[arg-type]
    err = np.linalg.norm(sol.p - truth, axis=1)
    dist = np.linalg.norm(np.diff(truth, axis=0), axis=1).sum()
    assert np.sqrt(np.mean(err**2)) < 0.02 * dist
    assert np.all(np.isfinite(sol.sigma_p))
    in_gap = (inp.t > 30) & (inp.t < 40)
    before = (inp.t > 10) & (inp.t < 19)
    assert sol.sigma_p[in_gap, 0].mean() > sol.sigma_p[before, 0].mean()
    step = np.linalg.norm(np.diff(sol.p, axis=0), axis=1) / np.diff(inp.t)
    assert step.max() < 1.5  # never faster than the robot could swim (thrust + current)


def test_speed_prior_sigma_measures_the_fast_current() -> None:
    cfg = GraphConfig()
    still, _ = _inputs(120.0, gap=False, current_amp=0.0)
    surge, _ = _inputs(120.0, gap=False, current_amp=0.3)
    rms = fast_water_speed_rms(surge, cfg.thrust_speed_mps)
    assert 0.6 * 0.3 / np.sqrt(2) < rms < 1.4 * 0.3 / np.sqrt(2)  # a sine's RMS
    assert fast_water_speed_rms(still, cfg.thrust_speed_mps) < 0.05
    assert water_speed_sigma(still, cfg) == pytest.approx(cfg.water_speed_floor_mps)
    assert water_speed_sigma(surge, cfg) == pytest.approx(min(2 * rms, 0.5))
    fixed = cfg.model_copy(update={"water_speed_sigma_auto": False})
    assert water_speed_sigma(still, fixed) == cfg.water_speed_sigma_mps
    few = _inputs(5.0, gap=False)[0]  # too little VO to measure: the cap
    assert water_speed_sigma(few, cfg) == cfg.water_speed_sigma_mps
