"""VO and the sonar scale on the simulator's own rendered down frames (JPEG, pixel noise):
tracked over coral with a correct direction and scale, honestly untracked over sand."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipelines.odometry.bundle import refine_keyframes
from pipelines.odometry.config import ScaleConfig, VOConfig
from pipelines.odometry.geometry import R_BC_DOWN
from pipelines.odometry.scale import keyframe_scales, pair_ratio_stats
from pipelines.odometry.vo import VisualOdometry, VOKeyframes
from pipelines.sim import CameraConfig, PinholeCamera, World, render, rotation
from pipelines.sim.render import encode_jpeg

FPS = 15.0
SPEED = 0.41
YAW_RATE = 0.08  # rad/s


@pytest.fixture(scope="module")
def world() -> World:
    return World.from_preset("calm", 3)


def _start(world: World, coral: bool) -> tuple[float, float]:
    """A start whose 3 m swim east stays over coral (or over bare sand)."""
    xs = np.arange(20.0, world.size - 20.0, 1.0)
    gx, gy = np.meshgrid(xs, xs)
    ok = np.ones(gx.shape, bool)
    for d in np.arange(-1.0, 4.0, 0.25):
        for dy in (-1.0, 0.0, 1.0):
            c = world.is_coral(gx + d, gy + dy)
            ok &= c if coral else ~c
    if not coral:
        h = world.height(gx, gy)
        ok &= np.abs(h - np.median(h)) < 0.1  # flat sand, no rock
    i = np.flatnonzero(ok.ravel())
    assert len(i), "no suitable start in this world"
    j = i[len(i) // 2]
    return float(gx.ravel()[j]), float(gy.ravel()[j])


def _swim(world: World, coral: bool, seconds: float = 3.0) -> tuple[VOKeyframes, dict[int, tuple]]:
    cam = PinholeCamera.make("down", CameraConfig())
    x0, y0 = _start(world, coral)
    z = float(world.height(x0, y0)) + 1.5
    rng = np.random.default_rng(0)
    truth: dict[int, tuple] = {}

    def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
        yaw = YAW_RATE * t
        p = np.array([x0 + SPEED * t, y0 + 0.05 * t, z])
        return p, rotation(yaw, 0.0)

    def prior(a_ns: int, b_ns: int) -> np.ndarray:
        rb = pose(a_ns * 1e-9)[1].T @ pose(b_ns * 1e-9)[1]
        return R_BC_DOWN.T @ rb @ R_BC_DOWN

    # the observations kept for the bundle refinement's test (the VO itself is the same)
    vo = VisualOdometry(cam.K, VOConfig(bundle_window=5), rotation_prior=prior)
    for i in range(int(seconds * FPS)):
        t_ns = int(round(i * 1e9 / FPS))
        p, r = pose(t_ns * 1e-9)
        out = render(world, cam, p, r, rng, 1.5)
        img = cv2.imdecode(np.frombuffer(encode_jpeg(out.image, 90), np.uint8), 0)
        # the sonar: nearest terrain within the 30 deg cone about the optical axis
        rays = cam.camera_rays().reshape(out.distance.shape + (3,))
        cone = rays[..., 2] >= np.cos(np.radians(30.0))
        truth[t_ns] = (p, r, float(np.min(out.distance[cone])))
        vo.push(t_ns, i, img)
    return vo.result(), truth


@pytest.fixture(scope="module")
def coral_swim(world: World) -> tuple[VOKeyframes, dict[int, tuple]]:
    return _swim(world, coral=True, seconds=4.0)


@pytest.mark.slow
def test_vo_tracks_over_coral_with_correct_direction_and_sonar_scale(
    coral_swim: tuple[VOKeyframes, dict[int, tuple]],
) -> None:
    kf, truth = coral_swim
    assert len(kf) >= 6
    assert kf.tracked[1:].mean() >= 0.8, kf.tracked
    r_kf = np.array([truth[int(t)][2] for t in kf.t_ns])
    s = keyframe_scales(kf.points, kf.tracked, r_kf, ScaleConfig())
    ang, rel = [], []
    for k in np.flatnonzero(kf.tracked):
        p0, r0, _ = truth[int(kf.t_ns[k - 1])]
        p1, _, _ = truth[int(kf.t_ns[k])]
        t_true = r0.T @ (p1 - p0)  # body frame of keyframe k-1, metres
        t_est = R_BC_DOWN @ kf.t_cam[k] / s[k]
        cosang = t_est @ t_true / np.linalg.norm(t_est) / np.linalg.norm(t_true)
        ang.append(np.degrees(np.arccos(min(1.0, cosang))))
        rel.append(np.linalg.norm(t_est) / np.linalg.norm(t_true) - 1.0)
    assert np.median(ang) < 3.0, ang
    assert np.median(np.abs(rel)) < 0.05, rel
    assert abs(np.mean(rel)) < 0.05, rel


def _raw_scale_errors(kf: VOKeyframes, truth: dict[int, tuple]) -> np.ndarray:
    """|s_hat / s_true - 1| per tracked pair (s_true: one unit, the baseline, per metre)."""
    r_kf = np.array([truth[int(t)][2] for t in kf.t_ns])
    s = keyframe_scales(kf.points, kf.tracked, r_kf, ScaleConfig())
    out = []
    for k in np.flatnonzero(kf.tracked):
        base = np.linalg.norm(truth[int(kf.t_ns[k])][0] - truth[int(kf.t_ns[k - 1])][0])
        out.append(abs(s[k] * base - 1.0))
    return np.asarray(out)


@pytest.mark.slow
def test_bundle_refinement_brings_each_pair_nearer_the_true_scale(
    coral_swim: tuple[VOKeyframes, dict[int, tuple]],
) -> None:
    """The same rendered swim, each pair re-solved in a window of five keyframes with the
    same rotations: the sonar estimates of single pairs (no smoothing) move towards the
    truth, and the translation directions stay right."""
    kf, truth = coral_swim
    cam = PinholeCamera.make("down", CameraConfig())
    ref = refine_keyframes(kf, cam.K, window=5)
    assert len(ref) == len(kf) and (ref.tracked == kf.tracked).all()
    e0, e1 = _raw_scale_errors(kf, truth), _raw_scale_errors(ref, truth)
    assert np.median(e1) < 0.9 * np.median(e0), (np.median(e0), np.median(e1))
    assert np.median(e1) < 0.05, e1
    for k in np.flatnonzero(kf.tracked):
        cosang = ref.t_cam[k] @ kf.t_cam[k] / np.linalg.norm(ref.t_cam[k])
        assert np.degrees(np.arccos(min(1.0, cosang))) < 5.0
    # the ratios' standard errors the smoothing will use are the two-view pairs'
    two_view = pair_ratio_stats(kf.points, kf.point_ids, kf.tracked, kf.r_cam, kf.t_cam)[1]
    assert ref.ratio_sigma is not None
    np.testing.assert_array_equal(ref.ratio_sigma, two_view)
    # without kept observations (the default VO) nothing is refined
    bare = replace(kf, obs_ids=[], obs_px=[])
    assert refine_keyframes(bare, cam.K, window=5) is bare


@pytest.mark.slow
def test_vo_says_untracked_over_sand(world: World) -> None:
    kf, _ = _swim(world, coral=False, seconds=2.0)
    assert kf.tracked.mean() < 0.2, kf.tracked
    # re-anchoring: featureless frames give a keyframe per max gap, not one per frame
    assert len(kf) <= 2.0 / VOConfig().max_keyframe_gap_s + 2
