"""The VO's translation direction with the gyro's rotation held: the algebraic fit over the
epipolar planes, and its refinement to the least Cauchy-robust Sampson distance."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipelines.odometry.vo import refine_translation, sampson_distances, translation_direction

F = 95.0  # px, the simulator's down camera


def _scene(rng: np.random.Generator, n: int = 150) -> tuple[np.ndarray, ...]:
    """A downward camera 1-2.5 m over rough terrain moving mostly across the image (as the robot
    swims), with a slight descent: rotation r, unit t (``x_k = r x_{k-1} + t``) and the exact
    normalised correspondences (n, 3) of the points in both cameras."""
    r = Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix()
    t = np.array([rng.normal(0, 0.2), 1.0, rng.normal(0.1, 0.05)])
    t /= np.linalg.norm(t)
    xy = rng.uniform(-0.8, 0.8, (n, 2))
    z = rng.uniform(1.0, 2.5, n) * 12.0  # depth in baselines (8 px of parallax or so)
    x1 = np.c_[xy * z[:, None], z]
    x2 = x1 @ r.T + t
    return r, t, x1 / x1[:, 2:], x2 / x2[:, 2:]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions up to sign, degrees."""
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(c, 1.0))))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_exact_correspondences_give_the_true_direction(seed: int) -> None:
    rng = np.random.default_rng(seed)
    r, t, u1, u2 = _scene(rng)
    assert np.max(np.abs(sampson_distances(t, r, u1, u2))) < 1e-12
    # the sign of t is not observable from the epipolar constraint
    np.testing.assert_allclose(np.abs(sampson_distances(-t, r, u1, u2)), 0.0, atol=1e-12)
    assert _angle_deg(translation_direction(r, u1, u2), t) < 1e-6
    start = Rotation.from_rotvec(np.radians(3.0) * np.array([1.0, 0, 0])).apply(t)
    refined = refine_translation(start, r, u1, u2, F, 0.5)
    assert abs(np.linalg.norm(refined) - 1.0) < 1e-12
    assert _angle_deg(refined, t) < 1e-4


def test_refinement_beats_the_algebraic_fit_on_noisy_tracks_with_drift() -> None:
    """0.15 px of tracking noise and a fifth of the tracks drifted by 0.4-0.9 px in a random
    direction (inside RANSAC's 1 px): over 80 scenes the refined direction is closer to the
    truth on average and in most scenes (measured: 0.52 -> 0.39 deg mean, better in 69 %)."""
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(80):
        r, t, u1, u2 = _scene(rng)
        n = len(u1)
        noise = rng.normal(0, 0.15 / F, (n, 2))
        drift = rng.random(n) < 0.2
        ang = rng.uniform(0, 2 * np.pi, int(drift.sum()))
        mag = rng.uniform(0.4, 0.9, int(drift.sum())) / F
        noise[drift] += np.c_[mag * np.cos(ang), mag * np.sin(ang)]
        v2 = u2.copy()
        v2[:, :2] += noise
        alg = translation_direction(r, u1, v2)
        ref = refine_translation(alg, r, u1, v2, F, 0.5)
        errs.append((_angle_deg(alg, t), _angle_deg(ref, t)))
    e = np.array(errs)
    assert e[:, 1].mean() < 0.85 * e[:, 0].mean(), e.mean(axis=0)
    assert np.mean(e[:, 1] < e[:, 0]) > 0.6


def test_refinement_keeps_the_start_where_it_cannot_run() -> None:
    rng = np.random.default_rng(3)
    r, t, u1, u2 = _scene(rng, 20)
    u1[0, 0] = np.nan  # a broken correspondence: the residuals are not finite
    start = np.array([0.0, 2.0, 0.0])
    np.testing.assert_allclose(refine_translation(start, r, u1, u2, F, 0.5), [0.0, 1.0, 0.0])
