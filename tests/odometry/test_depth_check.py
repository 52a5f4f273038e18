"""The depth sensor as a check on the VO's directions (depth_check.py): a pair whose direction
implies vertical motion the depth sensor did not see is untracked, and the rest stay."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipelines.odometry import OdometryConfig, run_odometry
from pipelines.odometry.config import ScaleConfig
from pipelines.odometry.depth_check import depth_noise, untrack, vertical_residuals
from pipelines.odometry.geometry import R_BC_DOWN
from pipelines.odometry.synthetic import synthetic_log_tables
from pipelines.odometry.vo import VOKeyframes
from storage import Lake


def _swim(n: int, seed: int) -> tuple[VOKeyframes, np.ndarray, np.ndarray, np.ndarray]:
    """Keyframes of a swim that climbs and dives, each tracked pair's direction exact (camera
    k in camera k-1, in a unit of its own); rotations body to world, positions and depth."""
    rng = np.random.default_rng(seed)
    r_wb = Rotation.from_euler(
        "xyz", np.c_[rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), rng.uniform(-3, 3, n)]
    ).as_matrix()
    step = np.c_[rng.uniform(0.05, 0.2, n), rng.normal(0, 0.02, n), rng.normal(0, 0.05, n)]
    p = np.cumsum(step, axis=0)
    tracked = np.r_[False, rng.random(n - 1) < 0.8]
    t_cam = np.zeros((n, 3))
    for k in np.flatnonzero(tracked):
        c = R_BC_DOWN.T @ r_wb[k - 1].T @ (p[k] - p[k - 1])
        t_cam[k] = c * rng.uniform(0.5, 20.0)  # the pair's unit is its own
    z = np.zeros(n, np.int32)
    seg = np.where(tracked, np.cumsum(tracked & ~np.r_[False, tracked[:-1]]) - 1, -1)
    kf = VOKeyframes(
        t_ns=np.arange(n, dtype=np.int64), frame_idx=np.arange(n, dtype=np.int64),
        tracked=tracked, n_tracks=z + 50, n_inliers=z + 40, segment=seg.astype(np.int32),
        r_cam=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), t_cam=t_cam,
        points=[np.ones((5, 3)) if t else np.zeros((0, 3)) for t in tracked],
        point_ids=[np.arange(5) if t else np.zeros(0, np.int64) for t in tracked],
    )  # fmt: skip
    return kf, r_wb, p, -p[:, 2]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_exact_directions_agree_with_depth_in_any_unit_and_attitude(seed: int) -> None:
    kf, r_wb, p, depth = _swim(40, seed)
    res = vertical_residuals(kf, r_wb, p, depth)
    assert np.all(np.isnan(res[~kf.tracked]))
    assert np.allclose(res[kf.tracked], 0.0, atol=1e-9)


def test_a_direction_read_as_a_climb_is_found_and_untracked() -> None:
    kf, r_wb, p, depth = _swim(30, 3)
    k = int(np.flatnonzero(kf.tracked)[5])
    # the pair's direction tilted towards the optical axis (the world's vertical) by 20 deg
    true_up = -(depth[k] - depth[k - 1])
    tilt = Rotation.from_rotvec(np.radians(20) * np.cross([0, 0, 1.0], kf.t_cam[k]) /
                                np.linalg.norm(np.cross([0, 0, 1.0], kf.t_cam[k])))  # fmt: skip
    kf.t_cam[k] = tilt.apply(kf.t_cam[k])
    res = vertical_residuals(kf, r_wb, p, depth)
    w = r_wb[k - 1] @ R_BC_DOWN @ kf.t_cam[k]
    implied = w[2] / np.linalg.norm(w) * np.linalg.norm(p[k] - p[k - 1])
    assert res[k] == pytest.approx(implied - true_up) and abs(res[k]) > 0.02
    bad = np.abs(np.nan_to_num(res)) > 0.015
    assert np.flatnonzero(bad).tolist() == [k]
    out = untrack(kf, bad)
    assert not out.tracked[k] and out.tracked.sum() == kf.tracked.sum() - 1
    assert len(out.points[k]) == 0 and np.all(out.t_cam[k] == 0) and out.n_inliers[k] == 0
    # runs of tracked keyframes are numbered again, the pair now breaking its run
    tr = out.tracked
    starts = np.flatnonzero(tr & ~np.r_[False, tr[:-1]])
    assert out.segment[~tr].tolist() == [-1] * int((~tr).sum())
    assert [int(out.segment[s]) for s in starts] == list(range(len(starts)))
    assert kf.tracked[k]  # the input is left as it was


def test_no_depth_checks_nothing() -> None:
    kf, r_wb, p, depth = _swim(20, 1)
    depth[:] = np.nan
    assert np.all(np.isnan(vertical_residuals(kf, r_wb, p, depth)))
    assert untrack(kf, np.zeros(20, bool)) is kf


@pytest.mark.slow
def test_the_stage_untracks_what_depth_contradicts_and_says_so(tmp_path: object) -> None:
    """On a rendered log, a tolerance below the depth sensor's noise untracks pairs, warns
    and writes them untracked; where that is most pairs, the disagreement is systematic and
    none is untracked; the default leaves the clean log's pairs tracked."""
    lake = Lake(tmp_path)  # type: ignore[arg-type]
    with lake.transaction() as tx:
        for name, cols in synthetic_log_tables("log1", 12.0, seed=4, texture=1.0).items():
            tx.write(name, "log1", pl.DataFrame(cols))
    force = OdometryConfig().vo.model_copy(update={"force": True})
    tight = ScaleConfig(depth_check_sigmas=0.05, depth_check_m=1e-4, depth_check_max_frac=1.0)
    r = run_odometry(lake.root, config=OdometryConfig(scale=tight)).logs[0]
    assert any("untracked: their direction" in w for w in r.warnings)
    vo = lake.read("vo", "log1")
    loose = run_odometry(lake.root, config=OdometryConfig(vo=force)).logs[0]
    assert not any("depth sensor" in w for w in loose.warnings)
    assert loose.vo_tracked_frac > r.vo_tracked_frac
    assert vo.filter(pl.col("tracked")).height < lake.read("vo", "log1").filter(
        pl.col("tracked")).height  # fmt: skip
    guarded = tight.model_copy(update={"depth_check_max_frac": 0.05})
    g = run_odometry(lake.root, config=OdometryConfig(vo=force, scale=guarded)).logs[0]
    assert any("systematic" in w and "none untracked" in w for w in g.warnings)
    assert g.vo_tracked_frac == loose.vo_tracked_frac


@settings(max_examples=20, deadline=None)
@given(st.floats(0.001, 0.05), st.integers(0, 10_000))
def test_the_depth_noise_is_measured_from_the_samples(sigma: float, seed: int) -> None:
    """A 10 Hz depth series of a swim that climbs and dives with a 9 s surge, plus white noise:
    the second differences give its sigma back within 10 %; the motion alone gives ~0."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 300.0, 0.1)
    z = 5.0 + 0.5 * np.sin(t / 20.0) + 0.05 * np.sin(2 * np.pi * t / 9.0)
    assert depth_noise(z) < 2e-4
    assert depth_noise(z + rng.normal(0, sigma, len(t))) == pytest.approx(sigma, rel=0.1)
    assert np.isnan(depth_noise(z[:5]))
