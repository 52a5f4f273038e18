"""Twin tests with known answers for each factor, the solvers and the sonar scale."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from pipelines.odometry.config import GraphConfig, ScaleConfig
from pipelines.odometry.geometry import triad
from pipelines.odometry.graph import GraphInputs, imu_params, preintegrate
from pipelines.odometry.scale import scale_estimate, smooth_scales
from pipelines.odometry.solvers import solve
from pipelines.odometry.synthetic import B_WORLD, simulate_swim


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


def test_smooth_scales_horizon_and_segments() -> None:
    raw = np.array([np.nan, 1, 2, 3, np.nan, 10, 20])
    seg = np.array([0, 0, 0, 0, 0, 1, 1], np.int32)
    out = smooth_scales(raw, seg, 2)
    assert np.allclose(out, [1, 1, 1.5, 2.5, 2.5, 10, 15])


def _inputs(seconds: float, gap: bool) -> tuple[GraphInputs, np.ndarray]:
    s = simulate_swim(seconds, seed=3)
    idx = np.arange(0, len(s.t), 20)
    n = len(idx)
    rng = np.random.default_rng(0)
    vo_r, vo_t, ok = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros(n, bool)
    for k in range(1, n):
        a, b = idx[k - 1], idx[k]
        vo_r[k] = s.r_wb[a].T @ s.r_wb[b]
        vo_t[k] = s.r_wb[a].T @ (s.p[b] - s.p[a]) * (1 + rng.normal(0, 0.02))
        ok[k] = not (gap and 20 < s.t[b] < 40)
    mag = s.mag[idx] - s.hard_iron
    r0 = triad(s.accel[idx], mag, B_WORLD)
    p0 = np.zeros((n, 3))
    p0[:, 2] = -s.depth[idx]
    p0[:, :2] = s.p[0, :2] + np.linspace(0, 1, n)[:, None] * 0  # deliberately poor start
    v0 = r0 @ np.array([0.41, 0, 0])
    t = s.t[idx]
    inp = GraphInputs(
        t, s.t, s.gyro, s.accel, s.depth[idx], mag, s.accel[idx], ok, vo_r, vo_t, r0, p0, v0
    )
    return inp, s.p[idx]


@pytest.mark.parametrize("solver", ["batch", "isam2", "fixed-lag"])
def test_solvers_recover_trajectory_and_sigmas_grow_in_outage(solver: str) -> None:
    inp, truth = _inputs(60.0, gap=True)
    sol = solve(inp, GraphConfig(fixed_lag_s=10.0), solver)  # type: ignore[arg-type]
    err = np.linalg.norm(sol.p - truth, axis=1)
    dist = np.linalg.norm(np.diff(truth, axis=0), axis=1).sum()
    assert np.sqrt(np.mean(err**2)) < 0.02 * dist
    assert np.all(np.isfinite(sol.sigma_p))
    in_gap = (inp.t > 30) & (inp.t < 40)
    before = (inp.t > 10) & (inp.t < 19)
    assert sol.sigma_p[in_gap, 0].mean() > sol.sigma_p[before, 0].mean()
    step = np.linalg.norm(np.diff(sol.p, axis=0), axis=1) / np.diff(inp.t)
    assert step.max() < 1.5  # never faster than the robot could swim (thrust + current)
