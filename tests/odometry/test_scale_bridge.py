"""Known-answer and property tests of the links across VO outages (scale.bridge_outages): the
unit ratio from the rigid distances between tracks that survive an outage, and what it does
for a short run whose every sonar estimate is spoiled."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipelines.odometry.config import ScaleConfig
from pipelines.odometry.scale import bridge_outages, pair_ratio_stats, smooth_vo_scales
from pipelines.odometry.vo import VOKeyframes
from tests.odometry.conftest import line_keyframes as _keyframes


def _ratios(kf: VOKeyframes) -> tuple[np.ndarray, np.ndarray]:
    return pair_ratio_stats(kf.points, kf.point_ids, kf.tracked, kf.r_cam, kf.t_cam)


def test_a_bridge_is_the_ratio_of_the_units_on_both_sides_of_the_outage() -> None:
    rng = np.random.default_rng(3)
    base = rng.uniform(0.05, 0.2, 30)
    tracked = np.r_[False, np.ones(30, bool)]
    tracked[[12, 13, 20]] = False  # two outages: two keyframes, then one
    kf = _keyframes(base, tracked)
    rho, sig = _ratios(kf)
    assert np.isnan(rho[[12, 13, 14, 20, 21]]).all()
    b_rho, b_sig = bridge_outages(kf, rho, sig)
    s = np.r_[np.nan, 1.0 / base]  # units per metre of each pair
    assert b_rho[14] == pytest.approx(s[14] / s[11], rel=1e-9)
    assert b_rho[21] == pytest.approx(s[21] / s[19], rel=1e-9)
    assert (b_rho[[12, 13, 20]] == 1.0).all() and (b_sig[[12, 13, 20]] == 0.0).all()
    assert b_sig[14] < 1e-9
    linked = np.isfinite(rho)
    assert np.array_equal(b_rho[linked], rho[linked])  # the links that exist are kept
    # switched off, or too few tracks survive: nothing changes
    off = bridge_outages(kf, rho, sig, max_sigma=0.0)
    assert np.array_equal(off[0], rho, equal_nan=True)
    few = bridge_outages(kf, rho, sig, min_shared=10_000)
    assert np.array_equal(few[0], rho, equal_nan=True)


def test_a_noisy_bridge_is_refused_by_its_standard_error() -> None:
    base = np.full(20, 0.1)
    tracked = np.r_[False, np.ones(20, bool)]
    tracked[10] = False
    kf = _keyframes(base, tracked)
    rng = np.random.default_rng(0)
    kf.points[11] = kf.points[11] * rng.lognormal(0, 0.5, (len(kf.points[11]), 1))
    rho, sig = _ratios(kf)
    b_rho, _ = bridge_outages(kf, rho, sig, max_sigma=0.02)
    assert np.isnan(b_rho[[10, 11]]).all()


@settings(max_examples=40, deadline=None)
@given(
    rot=st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
    shift=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    log_m=st.floats(-2, 2),
)
def test_the_rigid_distance_ratio_ignores_the_unknown_motion(
    rot: list[float], shift: list[float], log_m: float
) -> None:
    """Whatever the motion across the outage, the shared points' distances give the ratio."""
    rng = np.random.default_rng(1)
    pa = rng.normal(0, 1, (50, 3)) + [0, 0, 10]
    pb = np.exp(log_m) * (pa @ Rotation.from_rotvec(rot).as_matrix().T + np.array(shift))
    ids = np.arange(50, dtype=np.int64)
    z = np.zeros(3, np.int64)
    kf = VOKeyframes(
        t_ns=z.copy(), frame_idx=z.copy(), tracked=np.array([True, False, True]),
        n_tracks=z.astype(np.int32), n_inliers=z.astype(np.int32), segment=z.astype(np.int32),
        r_cam=np.broadcast_to(np.eye(3), (3, 3, 3)).copy(), t_cam=np.zeros((3, 3)),
        points=[pa, np.zeros((0, 3)), pb], point_ids=[ids, ids[:0], ids],
    )  # fmt: skip
    rho, _ = bridge_outages(kf, np.full(3, np.nan), np.full(3, np.nan))
    assert np.log(rho[2]) == pytest.approx(log_m, abs=1e-9)
    assert rho[1] == 1.0


def test_a_short_run_spoiled_throughout_takes_its_neighbours_level() -> None:
    """Five keyframes between two outages whose every estimate is 30 % too high (the sonar
    on a textureless rock): alone they have nothing to be rejected against; linked to the
    runs on both sides they are, and take those runs' level."""
    rng = np.random.default_rng(5)
    n = 80
    base = rng.uniform(0.05, 0.2, n)
    tracked = np.r_[False, np.ones(n, bool)]
    tracked[[40, 46]] = False  # the short run is 41..45
    kf = _keyframes(base, tracked, seed=2)
    s_true = np.r_[np.nan, 1.0 / base]
    raw = np.where(tracked, s_true * rng.normal(1, 0.01, n + 1), np.nan)
    raw[41:46] *= 1.3
    rho, sig = _ratios(kf)
    cfg = ScaleConfig()
    alone = smooth_vo_scales(raw, rho, sig, tracked, cfg)
    b_rho, b_sig = bridge_outages(kf, rho, sig)
    linked = smooth_vo_scales(raw, b_rho, b_sig, tracked, cfg)
    run = slice(41, 46)
    assert np.min(np.abs(alone[run] / s_true[run] - 1)) > 0.2
    assert np.max(np.abs(linked[run] / s_true[run] - 1)) < 0.05
    others = tracked & ~np.isin(np.arange(n + 1), np.arange(41, 46))
    assert np.max(np.abs(linked[others] / s_true[others] - 1)) < 0.05
