"""Minutes without VO (a robot at the surface, far above the bottom): the marginal position
sigmas come from gtsam's Cholesky where it works and from pivoted sparse LU (batch) or QR
(iSAM2, fixed-lag) where it calls the system indeterminate (the horizontal position tens of
metres loose beside centimetre depth); the evaluation reports a still VO-only track."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from pipelines.odometry.config import GraphConfig
from pipelines.odometry.graph import GraphInputs, build_factors
from pipelines.odometry.solvers import (
    _merge,
    _pose_covariances_sparse,
    solve_batch,
)
from pipelines.odometry.synthetic import simulate_swim, swim_graph_inputs


def _solved(
    seconds: float,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, GraphInputs, np.ndarray]:
    """A swim of ``seconds`` with no VO at all: its graph solved by LM, inputs, true positions."""
    inp, truth = swim_graph_inputs(simulate_swim(seconds, seed=2), step=50, outage_s=(-1.0, 1e9))
    groups = build_factors(inp, GraphConfig())
    graph = _merge([g.factors for g in groups])
    init = gtsam.Values()
    for g in groups:
        init.insert(g.values)
    res = gtsam.LevenbergMarquardtOptimizer(
        graph, init, gtsam.LevenbergMarquardtParams()
    ).optimize()
    return graph, res, inp, truth


def test_sparse_marginals_are_gtsams_where_cholesky_works() -> None:
    graph, res, inp, _ = _solved(60.0)
    n = inp.n
    m = gtsam.Marginals(graph, res)
    ref = np.stack([m.marginalCovariance(X(k)) for k in range(n)])
    got = _pose_covariances_sparse(graph, res, n)
    sd_ref, sd = (np.sqrt(np.einsum("kii->ki", c)) for c in (ref, got))
    assert np.allclose(sd, sd_ref, rtol=1e-6)
    assert np.abs(got - ref).max() <= 1e-6 * np.abs(ref).max()


def test_five_minutes_without_vo_still_give_growing_sigmas() -> None:
    graph, res, inp, truth = _solved(300.0)
    with pytest.raises(RuntimeError, match="Indeterminate"):
        gtsam.Marginals(graph, res)  # why the fallback exists
    sol = solve_batch(inp, GraphConfig())
    sig = sol.sigma_p
    assert np.isfinite(sig).all()
    horiz = np.hypot(sig[:, 0], sig[:, 1])
    assert horiz[0] < 0.01 and horiz[len(horiz) // 2] < horiz[-1] and horiz[-1] > 10.0
    assert np.all(sig[:, 2] < 0.05)  # depth stays known
    err = np.linalg.norm(sol.p[:, :2] - truth[:, :2], axis=1)
    assert np.all(err <= 3.0 * horiz + 0.05)  # the truth inside three sigmas


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["isam2", "fixed-lag"])
def test_incremental_solvers_survive_five_minutes_without_vo(solver: str) -> None:
    """iSAM2 and the fixed-lag smoother fall back to QR where Cholesky fails; their last
    horizontal sigma is the batch solve's."""
    from pipelines.odometry.solvers import solve

    inp, truth = swim_graph_inputs(simulate_swim(300.0, seed=2), step=50, outage_s=(-1.0, 1e9))
    cfg = GraphConfig(hard_iron_refine_passes=0)
    sol = solve(inp, cfg, solver)  # type: ignore[arg-type]
    ref = solve(inp, cfg, "batch")
    assert np.isfinite(sol.sigma_p).all()
    assert np.allclose(sol.sigma_p[-1, :2], ref.sigma_p[-1, :2], rtol=0.05)  # horizontal
    assert np.all(
        np.linalg.norm(sol.p[:, :2] - truth[:, :2], axis=1)
        <= 3 * np.hypot(*sol.sigma_p[:, :2].T) + 0.05
    )


def test_evaluation_of_a_still_estimate_gives_no_rpe_rather_than_failing() -> None:
    """VO-only where VO never tracked stands still: evo finds no pose pairs 10 m apart along
    it, so its RPE is NaN while its APE is still reported (and a moving one gets both)."""
    from pipelines.odometry.evaluation import evaluate, trajectory

    t = np.arange(0.0, 100.0, 0.5)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    ref = trajectory(t, np.c_[0.4 * t, np.zeros((len(t), 2))], q, "ground_truth")
    still, _, _ = evaluate(trajectory(t, np.zeros((len(t), 3)), q, "vo_only"), ref, "vo_only")
    assert np.isnan(still.rpe_rmse_m) and still.ape_rmse_m > 10.0
    moving, _, _ = evaluate(trajectory(t, np.c_[0.41 * t, np.zeros((len(t), 2))], q, "p"), ref, "p")
    assert np.isfinite(moving.rpe_rmse_m) and moving.ape_rmse_m < 1.0
