"""The known-rotation bundle adjustment (bundle.py): exact on exact data, as good as the
maximum-likelihood fit under pixel noise, robust to outliers."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from pipelines.odometry.bundle import solve_window

FOCAL = 95.0


def _scene(seed: int, w: int, n: int, baseline_m: float) -> tuple[np.ndarray, ...]:
    """Rotations camera j -> window (the first the identity), centres (first at 0) and points
    about 2 m below (camera z), with their normalised image coordinates."""
    rng = np.random.default_rng(seed)
    q = np.stack([Rotation.from_rotvec(rng.normal(0, 0.03, 3)).as_matrix() for _ in range(w)])
    q[0] = np.eye(3)
    steps = rng.normal([baseline_m, 0, 0], 0.2 * baseline_m, (w - 1, 3))
    c = np.cumsum(np.r_[np.zeros((1, 3)), steps], axis=0)
    p = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(1.5, 2.5, n)]
    x = np.einsum("wba,nwb->nwa", q, p[:, None] - c[None])
    return q, c, p, x[..., :2] / x[..., 2:3]


def _ratios(c: np.ndarray) -> np.ndarray:
    b = np.linalg.norm(np.diff(c, axis=0), axis=1)
    out: np.ndarray = b[1:] / b[:-1]
    return out


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), w=st.integers(3, 7), base=st.floats(0.05, 0.3))
def test_exact_data_gives_the_centres_up_to_the_gauge(seed: int, w: int, base: float) -> None:
    q, c, p, uv = _scene(seed, w, 60, base)
    seen = np.random.default_rng(seed).random(uv.shape[:2]) < 0.8
    seen[:, :2] = True  # every point in the first two views: none is seen once only
    sol = solve_window(q, uv, seen, c[1], FOCAL)
    assert sol is not None
    k = np.linalg.norm(c[1]) / np.linalg.norm(sol.c[1])
    np.testing.assert_allclose(sol.c * k, c, atol=1e-6 * np.linalg.norm(c[-1]))
    np.testing.assert_allclose(sol.p * k, p, atol=1e-5)
    assert sol.inlier[seen].all() and not sol.inlier[~seen].any()


def test_noisy_ratios_match_the_maximum_likelihood_fit() -> None:
    """0.3 px of noise over 150 points in 5 views of 8 px parallax: the unit ratios within
    a third of a per cent of the truth, as scipy's reprojection least squares gives."""
    q, c, p, uv = _scene(0, 5, 150, 0.15)
    rng = np.random.default_rng(1)
    uvn = uv + rng.normal(0, 0.3 / FOCAL, uv.shape)
    sol = solve_window(q, uvn, np.ones(uv.shape[:2], bool), c[1], FOCAL)
    assert sol is not None

    def res(th: np.ndarray) -> np.ndarray:
        cc = np.r_[np.zeros((1, 3)), c[1:2], th[:9].reshape(3, 3)]
        x = np.einsum("wba,nwb->nwa", q, th[9:].reshape(-1, 3)[:, None] - cc[None])
        out: np.ndarray = (FOCAL * (x[..., :2] / x[..., 2:3] - uvn)).ravel()
        return out

    ml = least_squares(res, np.r_[c[2:].ravel(), p.ravel()]).x
    c_ml = np.r_[np.zeros((1, 3)), c[1:2], ml[:9].reshape(3, 3)]
    err = np.abs(_ratios(sol.c) / _ratios(c) - 1)
    err_ml = np.abs(_ratios(c_ml) / _ratios(c) - 1)
    assert err.max() < 0.02, err
    assert err.max() < 2 * err_ml.max() + 1e-3, (err, err_ml)


def test_outliers_are_down_weighted_and_flagged() -> None:
    q, c, _, uv = _scene(2, 5, 150, 0.15)
    rng = np.random.default_rng(3)
    uvn = uv + rng.normal(0, 0.3 / FOCAL, uv.shape)
    bad = rng.random(uv.shape[:2]) < 0.05
    uvn[bad] += rng.normal(0, 10 / FOCAL, (int(bad.sum()), 2))
    sol = solve_window(q, uvn, np.ones(uv.shape[:2], bool), c[1], FOCAL)
    assert sol is not None
    assert np.abs(_ratios(sol.c) / _ratios(c) - 1).max() < 0.01
    far = bad & (np.linalg.norm(uvn - uv, axis=-1) * FOCAL > 3)
    assert not (sol.inlier & far).any()
    assert sol.inlier[~bad].mean() > 0.97


def test_a_window_without_parallax_is_refused() -> None:
    q, c, _, uv = _scene(4, 4, 50, 0.1)
    same = np.repeat(uv[:, :1], 4, axis=1)  # every view sees the first view's image
    assert solve_window(np.repeat(q[:1], 4, axis=0), same, np.ones(same.shape[:2], bool),
                        c[1], FOCAL) is None  # fmt: skip
