"""Properties of the goal sampler (the paper's relabelling rule with explicit bounds)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipelines.relabel import InputError
from pipelines.relabel.goals import GoalBatch, body_frame_goal, goal_seed, polar, sample_goals
from pipelines.relabel.sampler import GoalSampler


@st.composite
def trajectories(draw: st.DrawFn) -> dict[str, object]:
    lengths = draw(st.lists(st.integers(1, 30), min_size=1, max_size=6))
    n = sum(lengths)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # segment ids: increasing but not consecutive, to show any integer key works
    seg = np.repeat(np.cumsum(rng.integers(1, 5, len(lengths))), lengths)
    use_mask = draw(st.booleans())
    return {
        "lengths": lengths,
        "x": rng.normal(0, 20, n),
        "y": rng.normal(0, 20, n),
        "yaw": rng.uniform(-np.pi, np.pi, n),
        "seg": seg,
        "eligible": (rng.random(n) < 0.8) if use_mask else None,
        "tau": draw(st.integers(1, 25)),
        "k": draw(st.integers(1, 4)),
        "seed": seed,
    }


def _runs(seg: np.ndarray, elig: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Independent (loop) computation of step t and run length T of each row."""
    n = len(seg)
    ok = np.ones(n, bool) if elig is None else elig
    t = np.zeros(n, np.int64)
    T = np.zeros(n, np.int64)
    i = 0
    while i < n:
        j = i
        while j + 1 < n and seg[j + 1] == seg[i] and ok[j + 1] == ok[i]:
            j += 1
        t[i : j + 1] = np.arange(j - i + 1)
        T[i : j + 1] = j - i + 1
        i = j + 1
    return t, T


@settings(max_examples=150)
@given(trajectories())
def test_goals_obey_the_paper_bounds_and_geometry(tr: dict[str, object]) -> None:
    x, y, yaw, seg = tr["x"], tr["y"], tr["yaw"], tr["seg"]
    elig, tau, k = tr["eligible"], tr["tau"], tr["k"]
    assert isinstance(x, np.ndarray) and isinstance(seg, np.ndarray)
    assert isinstance(tau, int) and isinstance(k, int)
    b = sample_goals(x, y, yaw, seg, tau=tau, k=k, seed=tr["seed"], eligible=elig)  # type: ignore[arg-type]
    t, T = _runs(seg, elig)  # type: ignore[arg-type]
    ok = np.ones(len(x), bool) if elig is None else elig
    # exactly the rows that can have a goal get k goals each; the last step of a run has none
    expect_src = np.flatnonzero(ok & (T - 1 - t >= 1))
    np.testing.assert_array_equal(b.src, np.repeat(expect_src, k))
    np.testing.assert_array_equal(b.k, np.tile(np.arange(k), len(expect_src)))
    assert not np.any(np.isin(b.src, np.flatnonzero(t == T - 1)))
    # dt bounds, same segment, same run of eligible rows
    assert np.all(b.dt_steps >= 1)
    assert np.all(b.dt_steps <= np.minimum(tau, T[b.src] - 1 - t[b.src]))
    np.testing.assert_array_equal(b.dst - b.src, b.dt_steps)
    assert np.all(seg[b.dst] == seg[b.src])
    assert np.all(ok[b.dst])
    assert not b.negative.any()
    # geometry, recomputed with complex numbers: g = (p1 - p0) * exp(-i yaw0)
    g = ((x[b.dst] + 1j * y[b.dst]) - (x[b.src] + 1j * y[b.src])) * np.exp(-1j * yaw[b.src])  # type: ignore[index]
    np.testing.assert_allclose(b.gx, g.real, atol=1e-9)
    np.testing.assert_allclose(b.gy, g.imag, atol=1e-9)
    np.testing.assert_allclose(b.g_range, np.abs(g), atol=1e-9)
    assert np.all((b.g_bearing > -np.pi) & (b.g_bearing <= np.pi))
    big = np.abs(g) > 1e-6
    np.testing.assert_allclose(np.exp(1j * b.g_bearing[big]), g[big] / np.abs(g[big]), atol=1e-9)
    # deterministic
    b2 = sample_goals(x, y, yaw, seg, tau=tau, k=k, seed=tr["seed"], eligible=elig)  # type: ignore[arg-type]
    for f in ("src", "dst", "dt_steps", "gx", "gy", "g_range", "g_bearing", "negative", "k"):
        np.testing.assert_array_equal(getattr(b, f), getattr(b2, f))


@settings(max_examples=50)
@given(
    st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-np.pi, np.pi),
    st.floats(-1e3, 1e3), st.floats(-1e3, 1e3),
)  # fmt: skip
def test_body_frame_goal_matches_rotation_matrix(
    x0: float, y0: float, yaw0: float, x1: float, y1: float
) -> None:
    R = np.array([[np.cos(yaw0), -np.sin(yaw0)], [np.sin(yaw0), np.cos(yaw0)]])  # body->world
    expect = R.T @ np.array([x1 - x0, y1 - y0])
    gx, gy = body_frame_goal(
        np.array([x0]), np.array([y0]), np.array([yaw0]), np.array([x1]), np.array([y1])
    )
    np.testing.assert_allclose([gx[0], gy[0]], expect, atol=1e-9)


def test_forward_and_left_goals_have_the_expected_signs() -> None:
    # heading north (yaw = pi/2): a point to the north is ahead, a point to the west is left
    gx, gy = body_frame_goal(
        np.zeros(2), np.zeros(2), np.full(2, np.pi / 2), np.array([0.0, -1.0]), np.array([2.0, 0.0])
    )
    np.testing.assert_allclose(gx, [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(gy, [0.0, 1.0], atol=1e-12)
    r, b = polar(np.array([-1.0, -1.0, 0.0]), np.array([0.0, -0.0, -2.0]))
    np.testing.assert_allclose(r, [1.0, 1.0, 2.0])
    np.testing.assert_allclose(b, [np.pi, np.pi, -np.pi / 2])  # -pi maps to pi


def test_dt_is_uniform_chi_square() -> None:
    # 400 segments of 15 steps, tau 8: rows t <= 6 have max_dt 8, later rows 14-t
    T, tau, n_seg, k = 15, 8, 400, 20
    seg = np.repeat(np.arange(n_seg), T)
    z = np.zeros(len(seg))
    b = sample_goals(z, z, z, seg, tau=tau, k=k, seed=1234)
    t = b.src % T
    max_dt = np.minimum(tau, T - 1 - t)
    for m in np.unique(max_dt):
        dt = b.dt_steps[max_dt == m]
        counts = np.bincount(dt, minlength=m + 1)[1:]
        assert counts.size == m and dt.min() >= 1 and dt.max() <= m
        if m >= 2:
            p = stats.chisquare(counts).pvalue
            assert p > 1e-3, (m, counts, p)


def test_negatives_come_from_other_segments_at_the_requested_rate() -> None:
    seg = np.repeat(np.arange(20), 50)
    rng = np.random.default_rng(0)
    x, y, yaw = rng.normal(size=(3, len(seg)))
    elig = rng.random(len(seg)) < 0.9
    b = sample_goals(x, y, yaw, seg, tau=10, k=4, seed=7, eligible=elig, negative_fraction=0.25)
    neg = b.negative
    n = len(b)
    assert abs(neg.mean() - 0.25) < 4 * np.sqrt(0.25 * 0.75 / n)
    assert np.all(seg[b.dst[neg]] != seg[b.src[neg]])
    assert np.all(elig[b.dst])
    assert np.all(b.dt_steps[neg] == -1) and np.all(b.dt_steps[~neg] >= 1)
    gx, gy = body_frame_goal(x[b.src], y[b.src], yaw[b.src], x[b.dst], y[b.dst])
    np.testing.assert_allclose(b.gx, gx)
    # positives are the same draws as without negatives
    b0 = sample_goals(x, y, yaw, seg, tau=10, k=4, seed=7, eligible=elig)
    np.testing.assert_array_equal(b0.dst[~neg], b.dst[~neg])
    # one segment: no negative can be drawn
    one = sample_goals(x[:50], y[:50], yaw[:50], seg[:50], tau=5, seed=1, negative_fraction=0.5)
    assert len(one) == 49 and not one.negative.any()


def test_seed_changes_goals_and_rejects_bad_input() -> None:
    seg = np.repeat(np.arange(3), 40)
    z = np.linspace(0, 1, len(seg))
    a = sample_goals(z, z, z, seg, tau=10, seed=1)
    b = sample_goals(z, z, z, seg, tau=10, seed=2)
    assert not np.array_equal(a.dt_steps, b.dt_steps)
    with pytest.raises(InputError, match="contiguous"):
        sample_goals(z[:4], z[:4], z[:4], np.array([0, 1, 0, 1]), tau=2, seed=0)
    with pytest.raises(InputError, match="tau"):
        sample_goals(z, z, z, seg, tau=0, seed=0)
    with pytest.raises(InputError, match="yaw"):
        sample_goals(z, z, z[:3], seg, tau=2, seed=0)
    assert len(sample_goals(z[:0], z[:0], z[:0], seg[:0], tau=3, seed=0)) == 0
    assert isinstance(sample_goals(z[:1], z[:1], z[:1], seg[:1], tau=3, seed=0), GoalBatch)


def _samples(log_id: str, n_seg: int, length: int, seed: int) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    n = n_seg * length
    return pl.DataFrame(
        {
            "log_id": [log_id] * n,
            "t_ns": np.arange(n, dtype=np.int64) * 10,
            "frame_idx": np.arange(n, dtype=np.int64),
            "x": rng.normal(size=n),
            "y": rng.normal(size=n),
            "yaw": rng.uniform(-3, 3, n),
            "segment_id": np.repeat(np.arange(n_seg, dtype=np.int32), length),
            "step": np.tile(np.arange(length, dtype=np.int32), n_seg),
            "quality_ok": rng.random(n) < 0.9,
        }
    )


def test_sampler_epochs_differ_and_adding_a_log_keeps_other_logs_goals() -> None:
    a, b = _samples("aaaa", 3, 30, 0), _samples("bbbb", 2, 25, 1)
    one = GoalSampler(a, tau=6, seed=3, k=2)
    both = GoalSampler(pl.concat([b, a]), tau=6, seed=3, k=2)
    assert both.log_ids == ["aaaa", "bbbb"]
    g1 = one.frame(0)
    g2 = both.frame(0).filter(pl.col("log_id") == "aaaa")
    assert g1.equals(g2)
    assert not one.frame(1).equals(g1)  # fresh goals every epoch
    assert goal_seed(3, "aaaa", 0) != goal_seed(3, "bbbb", 0)
    # low-quality rows neither get nor serve as goals
    ok = set(a.filter("quality_ok")["frame_idx"].to_list())
    assert set(g1["frame_idx"].to_list()) <= ok and set(g1["goal_frame_idx"].to_list()) <= ok
    loose = GoalSampler(a, tau=6, seed=3, include_low_quality=True).frame(0)
    assert not set(loose["frame_idx"].to_list()) <= ok
