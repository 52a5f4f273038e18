"""Known-answer tests of the scale smoothing: unit ratios between VO pairs, the carried
H-estimate window (robust to one-sided runs of spoiled estimates), and the scale-accuracy
measurement of odometry-eval."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.odometry.evaluation import poses_scale, scale_accuracy, true_scales
from pipelines.odometry.scale import (
    consistent_estimates,
    level_consistent,
    pair_ratios,
    smooth_scales,
)


def _pairs(baselines: list[float], seed: int = 0) -> tuple[list, list, np.ndarray, np.ndarray]:
    """VO pairs over a random scene 2 m below cameras moving along x (camera axes = world):
    pair k's points in camera k in units of its own baseline, ids shared across pairs."""
    rng = np.random.default_rng(seed)
    scene = np.c_[rng.uniform(-1, 2, (200, 2)), rng.uniform(1.8, 2.2, 200)]
    c = np.r_[0.0, np.cumsum(baselines)]
    cams = np.c_[c, np.zeros((len(c), 2))]
    n = len(cams)
    pts, ids = [np.zeros((0, 3))], [np.zeros(0, np.int64)]
    r_cam, t_cam = np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3))
    for k in range(1, n):
        b = baselines[k - 1]
        keep = np.flatnonzero(rng.random(200) < 0.8)  # each pair sees most of the scene
        pts.append((scene[keep] - cams[k]) / b)
        ids.append(keep.astype(np.int64))
        t_cam[k] = (cams[k] - cams[k - 1]) / b
    return pts, ids, r_cam, t_cam


def test_pair_ratios_are_the_ratio_of_the_pairs_units() -> None:
    base = [0.10, 0.15, 0.05, 0.20]
    pts, ids, r_cam, t_cam = _pairs(base)
    tracked = np.array([False, True, True, True, True])
    rho = pair_ratios(pts, ids, tracked, r_cam, t_cam)
    assert np.isnan(rho[0]) and np.isnan(rho[1])  # no pair before pair 1
    s = 1.0 / np.array(base)  # units per metre of pairs 1..4
    assert rho[2:] == pytest.approx(s[1:] / s[:-1], rel=1e-9)
    # an untracked pair breaks the links on both sides; too few shared tracks too
    tracked[3] = False
    rho2 = pair_ratios(pts, ids, tracked, r_cam, t_cam)
    assert np.isnan(rho2[3]) and np.isnan(rho2[4]) and np.isfinite(rho2[2])
    ids_few = [i[:5] for i in ids]
    assert np.all(np.isnan(pair_ratios(pts, ids_few, tracked, r_cam, t_cam)))


def _series(n: int = 80, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s_true = 1.0 / rng.uniform(0.05, 0.25, n)  # every pair its own unit
    rho = np.r_[np.nan, s_true[1:] / s_true[:-1]] * np.r_[1.0, rng.normal(1, 0.003, n - 1)]
    s_hat = s_true * rng.normal(1.0, 0.02, n)
    return s_true, rho, s_hat


def test_smoothing_carries_estimates_into_one_unit() -> None:
    s_true, rho, s_hat = _series()
    raw_err = np.abs(s_hat / s_true - 1)
    for stat in ("mean", "median", "shorth"):
        sm = smooth_scales(s_hat, rho, 10, stat)
        err = np.abs(sm / s_true - 1)
        assert np.median(err) < 0.6 * np.median(raw_err), stat
    # without carrying (ratios taken as 1) the window mixes units and fails badly
    wrong = smooth_scales(s_hat, np.r_[np.nan, np.ones(len(s_hat) - 1)], 10, "mean")
    assert np.median(np.abs(wrong / s_true - 1)) > 0.2


def test_shorth_rejects_a_one_sided_run_that_the_mean_does_not() -> None:
    s_true, rho, s_hat = _series()
    spoiled = s_hat.copy()
    spoiled[30:42] *= 1.3  # the sonar ranging on a textureless rock: too high, for a while
    mean = smooth_scales(spoiled, rho, 10, "mean")
    robust = smooth_scales(spoiled, rho, 30, "shorth")
    assert np.max(np.abs(mean[30:42] / s_true[30:42] - 1)) > 0.1
    assert np.max(np.abs(robust / s_true - 1)) < 0.05


def test_smoothing_does_not_cross_a_broken_link_and_needs_support() -> None:
    s_true, rho, s_hat = _series(40)
    rho[20] = np.nan  # pairs 19 and 20 share no tracks
    s_hat[20:] = np.nan
    sm = smooth_scales(s_hat, rho, 10, "shorth")
    assert np.all(np.isfinite(sm[:20])) and np.all(np.isnan(sm[20:]))
    s2 = s_hat.copy()
    s2[:17] = np.nan  # three estimates left in the first run, all three right
    s2[17:20] = s_true[17:20]
    assert np.all(np.isnan(smooth_scales(s2, rho, 10, "shorth", min_support=5)[:20]))
    assert np.all(np.isfinite(smooth_scales(s2, rho, 10, "shorth", min_support=3)[:20]))


def test_scale_accuracy_known_answer() -> None:
    gt_t = np.linspace(0, 10, 1001)
    gt_p = np.c_[0.3 * gt_t, np.zeros(1001), -2.0 + 0 * gt_t]
    kf_t = np.arange(0, 10.5, 0.5)  # baselines 0.15 m: true scale 1/0.15
    s_true = true_scales(kf_t, gt_t, gt_p)
    assert s_true[1:] == pytest.approx(1 / 0.15) and np.isnan(s_true[0])
    n = len(kf_t)
    tracked = np.ones(n, bool)
    tracked[0] = tracked[5] = False
    err = np.zeros(n)
    err[[1, 2]] = [0.10, -0.07]  # two outside 5 %
    err[3] = 0.049
    est = s_true * (1 + err)
    est[[4, 6]] = np.nan  # two tracked without an estimate
    a = scale_accuracy(kf_t, tracked, est, gt_t, gt_p)
    assert a.n_tracked == n - 2 and a.n_estimated == n - 4
    assert a.estimated_frac == pytest.approx((n - 4) / (n - 2))
    assert a.within_5pct_all == pytest.approx((n - 6) / (n - 2))
    assert a.within_5pct_estimated == pytest.approx((n - 6) / (n - 4))
    assert a.abs_err_median == pytest.approx(0.0, abs=1e-12)
    assert 0.049 <= a.abs_err_p95 <= 0.10


def test_poses_scale_is_the_pairs_units_over_the_poses_displacement() -> None:
    poses_t = np.linspace(0, 10, 101)  # 10 Hz poses along x at 0.3 m/s
    poses_p = np.c_[0.3 * poses_t, np.zeros(101), np.full(101, -2.0)]
    kf_t = np.array([0.0, 0.45, 1.0, 1.7])  # between the poses: interpolated
    t_cam = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    s = poses_scale(kf_t, t_cam, poses_t, poses_p)
    assert np.isnan(s[0])
    assert s[1:] == pytest.approx([2.0 / 0.135, 1.0 / 0.165, 3.0 / 0.21])


def test_a_run_longer_than_the_window_is_rejected_before_the_paper_mean() -> None:
    s_true, rho, s_hat = _series(120, seed=3)
    spoiled = s_hat.copy()
    spoiled[40:56] *= 1.3  # 16 in a row: more than the paper's window of 10 holds
    keep = consistent_estimates(spoiled, rho, window=30, tol=0.05)
    assert not keep[40:56].any()
    assert keep[:40].mean() > 0.9 and keep[56:].mean() > 0.9  # 2 % noise: about 2 sigma
    plain = smooth_scales(spoiled, rho, 10, "mean")
    cleaned = smooth_scales(np.where(keep, spoiled, np.nan), rho, 10, "mean")
    assert np.max(np.abs(plain[40:56] / s_true[40:56] - 1)) > 0.2
    assert np.max(np.abs(cleaned / s_true - 1)) < 0.05
    # a short linked run has no reference to judge by: its estimates are kept
    short = np.full(6, 5.0)
    assert consistent_estimates(short, np.r_[np.nan, np.ones(5)], window=30, min_support=10).all()
    assert not consistent_estimates(np.r_[np.nan, short], np.r_[np.nan, np.nan, np.ones(5)])[0]


def test_a_spoiled_run_ending_the_linked_run_breaks_its_level() -> None:
    s_true, rho, s_hat = _series(120, seed=4)
    spoiled = s_hat.copy()
    spoiled[95:] *= 1.25  # the last 25 of the run: most of any window of 30 around them
    window = consistent_estimates(spoiled, rho, window=30, tol=0.05)
    assert window[100:].mean() > 0.5  # the window's lowest third is spoiled too
    keep = level_consistent(spoiled, rho, window, tol=0.05, ref_n=20, persist=40)
    assert not keep[95:].any()
    assert keep[:95].mean() > 0.9
    cleaned = smooth_scales(np.where(keep, spoiled, np.nan), rho, 10, "mean")
    assert np.max(np.abs(cleaned / s_true - 1)) < 0.05
    # spoiled at the run's start: the backward pass finds it
    first = s_hat.copy()
    first[:25] *= 1.25
    keep = level_consistent(first, rho, consistent_estimates(first, rho), ref_n=20)
    assert not keep[:25].any() and keep[25:].mean() > 0.9
    # a level that holds for longer than `persist` is a new level, not a spoiled run
    step = s_hat.copy()
    step[60:] *= 1.2
    keep = level_consistent(step, rho, np.isfinite(step), ref_n=20, persist=10)
    assert keep[75:].mean() > 0.9

    # carried across uncertain links (ratios off by 3 % each), clean estimates drift away
    # from the level; the links' standard errors widen the tolerance and they stay
    drift_rho = rho.copy()
    drift_rho[60:80] *= 0.97
    fixed = level_consistent(s_hat, drift_rho, np.isfinite(s_hat), ref_n=20, persist=100)
    sig = np.full(len(rho), 0.001)
    sig[60:80] = 0.01
    widened = level_consistent(
        s_hat, drift_rho, np.isfinite(s_hat), ref_n=20, persist=100, rho_sigma=sig
    )
    assert fixed[60:100].mean() < 0.8 and widened.mean() > 0.95


def test_one_sided_reference_prefers_spread_clean_estimates_to_a_tight_spoiled_run() -> None:
    """Seed 6's keyframes 1483-1501 (a 10-minute surge log): a linked run of 19 whose first ten
    estimates are spoiled and whose last nine are clean but spread over 17 %, wider than the
    lowest-cluster reference's 8 % window. The log errors are the measured ones (carried into
    the run's first unit). The lowest cluster of a third is the spoiled one; the one-sided model
    keeps the clean estimates."""
    rng = np.random.default_rng(11)
    s_true = 1.0 / rng.uniform(0.05, 0.25, 19)
    rho = np.r_[np.nan, s_true[1:] / s_true[:-1]]
    spoiled = [0.181, 0.221, 0.228, 0.269, 0.202, 0.193, 0.327, 0.576, 0.242, 0.23]
    clean = [0.019, 0.021, 0.081, 0.006, -0.062, -0.046, -0.091, -0.08, -0.052]
    s_hat = s_true * np.exp(np.r_[spoiled, clean])
    lowest = consistent_estimates(s_hat, rho, window=30, tol=0.05)
    assert lowest[:10].sum() >= 5 and lowest[10:].sum() <= 1
    one_sided = consistent_estimates(s_hat, rho, window=30, tol=0.05, reference="one-sided")
    assert not one_sided[:10].any() and one_sided[10:].sum() >= 5
    # with clean estimates only, both references sit at their centre
    plain = s_true * np.exp(rng.normal(0, 0.02, 19))
    for ref in ("lowest", "one-sided"):
        assert consistent_estimates(plain, rho, window=30, tol=0.05, reference=ref).mean() > 0.9
