"""Solvers over the factor groups of graph.py: batch LM, iSAM2, fixed-lag smoother.

Each returns a :class:`GraphSolution` with the estimates and 1-sigma marginal position
sigmas in the world frame (metres).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, C, P, V, X
from numpy.typing import NDArray

from pipelines.odometry.config import GraphConfig, Solver
from pipelines.odometry.graph import GraphInputs, build_factors
from pipelines.odometry.heading import has_magnetometer, refine_hard_iron

__all__ = ["GraphSolution", "solve", "solve_batch", "solve_isam2", "solve_fixed_lag"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class GraphSolution:
    """Smoothed states at the keyframes (world frame) and timing figures."""

    t: F64
    p: F64  # (n, 3) m
    r: F64  # (n, 3, 3) body to world
    v: F64  # (n, 3) m/s
    bias: F64  # (n, 6) accel then gyro
    sigma_p: F64  # (n, 3) m, world axes
    solver: str
    error_before: float
    error_after: float
    build_s: float
    solve_s: float
    marginals_s: float
    n_factors: int
    #: hard-iron correction (tesla, body) the solve refined and subtracted from the field
    hard_iron_correction_t: F64 = field(default_factory=lambda: np.zeros(3))
    #: solves run (1 + hard-iron refinement passes)
    n_solves: int = 1


def _merge(groups: list[gtsam.NonlinearFactorGraph]) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    for h in groups:
        g.push_back(h)
    return g


def _world_sigma(r: F64, cov6: F64) -> F64:
    c = r @ cov6[3:, 3:] @ r.T
    return np.sqrt(np.maximum(np.diag(c), 0.0))


def _extract(vals: gtsam.Values, n: int) -> tuple[F64, F64, F64, F64]:
    p = np.zeros((n, 3))
    r = np.zeros((n, 3, 3))
    v = np.zeros((n, 3))
    b = np.zeros((n, 6))
    for k in range(n):
        pose = vals.atPose3(X(k))
        p[k] = pose.translation()
        r[k] = pose.rotation().matrix()
        v[k] = vals.atVector(V(k))
        b[k] = vals.atConstantBias(B(k)).vector()
    return p, r, v, b


#: tangent dimension of each state variable of graph.py, by its symbol's letter
_TANGENT_DIM = {"x": 6, "v": 3, "b": 6, "c": 3}


def _pose_covariances_sparse(graph: gtsam.NonlinearFactorGraph, vals: gtsam.Values, n: int) -> F64:
    """(n, 6, 6) marginal covariances of X(0..n-1) (gtsam's tangent order: rotation, then
    translation) from the graph linearised at ``vals``: the diagonal blocks of the inverse
    of J^T J, the whitened Jacobian's information, equilibrated (unit diagonal) and factored
    by SuperLU with pivoting. The same figures as ``gtsam.Marginals`` where its Cholesky
    works; this is for the graphs it calls indeterminate, where minutes without VO leave the
    horizontal position metres to tens of metres loose beside centimetre depth and gyro
    biases (a condition number near 1e15)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    tri = np.asarray(graph.linearize(vals).sparseJacobian_())
    rows, cols = tri[0].astype(np.int64) - 1, tri[1].astype(np.int64) - 1
    n_cols = int(cols.max())  # the last column is the right-hand side
    keep = cols < n_cols
    J = sp.csc_matrix((tri[2][keep], (rows[keep], cols[keep])), shape=(int(rows.max()) + 1, n_cols))
    H = (J.T @ J).tocsc()
    d = 1.0 / np.sqrt(np.maximum(H.diagonal(), 1e-300))
    lu = splu((sp.diags(d) @ H @ sp.diags(d)).tocsc())
    # columns in the natural key order (sorted keys), each key its tangent dimension
    offset, o = {}, 0
    for key in sorted(vals.keys()):
        offset[key] = o
        o += _TANGENT_DIM[chr(gtsam.Symbol(key).chr())]
    if o != n_cols:
        raise RuntimeError(f"sparse marginals: {o} tangent dimensions, the Jacobian has {n_cols}")
    out = np.zeros((n, 6, 6))
    for a in range(0, n, 256):
        ks = range(a, min(n, a + 256))
        idx = np.concatenate([np.arange(offset[X(k)], offset[X(k)] + 6) for k in ks])
        rhs = np.zeros((n_cols, idx.size))
        rhs[idx, np.arange(idx.size)] = d[idx]
        sol = d[:, None] * lu.solve(rhs)
        for j, k in enumerate(ks):
            blk = idx[6 * j : 6 * j + 6]
            out[k] = sol[blk][:, 6 * j : 6 * j + 6]
    return out


def pose_covariances(graph: gtsam.NonlinearFactorGraph, vals: gtsam.Values, n: int) -> F64:
    """(n, 6, 6) marginal covariances of X(0..n-1): ``gtsam.Marginals`` (Cholesky), or where
    it finds the system indeterminate, :func:`_pose_covariances_sparse` (pivoted LU)."""
    try:
        m = gtsam.Marginals(graph, vals)
        return np.stack([m.marginalCovariance(X(k)) for k in range(n)])
    except RuntimeError as e:
        if "Indeterminate" not in str(e):
            raise
    return _pose_covariances_sparse(graph, vals, n)


def solve_batch(
    inp: GraphInputs, cfg: GraphConfig, *, use_vo: bool = True, marginals: bool = True
) -> GraphSolution:
    """Levenberg-Marquardt over the whole log; the speed prior is re-centred between passes."""
    t0 = time.perf_counter()
    groups = build_factors(inp, cfg, use_vo=use_vo)
    graph = _merge([s.factors for s in groups])
    init = gtsam.Values()
    for s in groups:
        init.insert(s.values)
    build_s = time.perf_counter() - t0
    err0 = graph.error(init)
    t1 = time.perf_counter()
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-6)
    result = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()
    for _ in range(cfg.speed_prior_passes - 1):
        _, r, _, _ = _extract(result, inp.n)
        groups = build_factors(inp, cfg, r_speed=r, use_vo=use_vo)
        graph = _merge([s.factors for s in groups])
        result = gtsam.LevenbergMarquardtOptimizer(graph, result, params).optimize()
    solve_s = time.perf_counter() - t1
    p, r, v, b = _extract(result, inp.n)
    t2 = time.perf_counter()
    sig = np.full((inp.n, 3), np.nan)
    if marginals:
        cov = pose_covariances(graph, result, inp.n)
        for k in range(inp.n):
            sig[k] = _world_sigma(r[k], cov[k])
    return GraphSolution(
        inp.t, p, r, v, b, sig, "batch", err0, graph.error(result), build_s, solve_s,
        time.perf_counter() - t2, graph.size(),
    )  # fmt: skip


def _predict(
    vals: gtsam.Values, k: int, pim: gtsam.PreintegratedCombinedMeasurements
) -> tuple[gtsam.Pose3, F64, gtsam.imuBias.ConstantBias]:
    bias = vals.atConstantBias(B(k - 1))
    nav = pim.predict(gtsam.NavState(vals.atPose3(X(k - 1)), vals.atVector(V(k - 1))), bias)
    return nav.pose(), nav.velocity(), bias


def _incremental(
    inp: GraphInputs, cfg: GraphConfig, *, use_vo: bool, lag_s: float | None
) -> GraphSolution:
    """iSAM2 (``lag_s`` None) or the fixed-lag smoother, factored by Cholesky, or where that
    finds the system indeterminate (minutes without VO: :func:`pose_covariances`), again from
    the start by QR (slower, as well conditioned as the problem allows)."""
    try:
        return _incremental_with(inp, cfg, use_vo=use_vo, lag_s=lag_s, factorization="CHOLESKY")
    except RuntimeError as e:
        if "Indeterminate" not in str(e):
            raise
    return _incremental_with(inp, cfg, use_vo=use_vo, lag_s=lag_s, factorization="QR")


def _incremental_with(
    inp: GraphInputs, cfg: GraphConfig, *, use_vo: bool, lag_s: float | None, factorization: str
) -> GraphSolution:
    t0 = time.perf_counter()
    groups = build_factors(inp, cfg, use_vo=use_vo)
    build_s = time.perf_counter() - t0
    params = gtsam.ISAM2Params()
    params.setFactorization(factorization)
    params.setRelinearizeThreshold(0.01)
    params.relinearizeSkip = 1
    smoother = (
        gtsam.ISAM2(params) if lag_s is None else gtsam.IncrementalFixedLagSmoother(lag_s, params)
    )
    n = inp.n
    p = np.zeros((n, 3))
    r = np.zeros((n, 3, 3))
    v = np.zeros((n, 3))
    b = np.zeros((n, 6))
    sig = np.full((n, 3), np.nan)
    done = np.zeros(n, bool)
    latest = gtsam.Values()
    err0 = 0.0
    t1 = time.perf_counter()
    marg_s = 0.0
    oldest = 0

    def record(est: gtsam.Values, k: int) -> None:
        nonlocal marg_s
        pose = est.atPose3(X(k))
        p[k], r[k] = pose.translation(), pose.rotation().matrix()
        v[k] = est.atVector(V(k))
        b[k] = est.atConstantBias(B(k)).vector()
        tm = time.perf_counter()
        sig[k] = _world_sigma(r[k], smoother.marginalCovariance(X(k)))
        marg_s += time.perf_counter() - tm
        done[k] = True

    for s in groups:
        k = s.k
        vals = gtsam.Values()
        factors = s.factors
        if k == 0:
            vals = s.values
        else:
            # initialise from the IMU prediction; re-centre the speed prior on it
            assert s.pim is not None
            pose, vel, bias = _predict(latest, k, s.pim)
            vals.insert(X(k), pose)
            vals.insert(V(k), vel)
            vals.insert(B(k), bias)
            if cfg.current_model:
                vals.insert(C(k), latest.atVector(C(k - 1)))
                if cfg.surge_period_s:
                    vals.insert(P(k), latest.atVector(P(k - 1)))
            rs = inp.init_r.copy()
            rs[k] = pose.rotation().matrix()
            factors = build_factors_for(inp, cfg, k, rs, s)
        err0 += factors.error(_union(latest, vals))
        if lag_s is None:
            smoother.update(factors, vals)
            latest = smoother.calculateEstimate()
        else:
            stamps = {X(k): inp.t[k], V(k): inp.t[k], B(k): inp.t[k]}
            if cfg.current_model:
                stamps[C(k)] = inp.t[k]
                if cfg.surge_period_s:
                    stamps[P(k)] = inp.t[k]
            smoother.update(factors, vals, stamps)  # type: ignore[call-overload,arg-type]
            latest = smoother.calculateEstimate()
            while oldest < k and inp.t[k] - inp.t[oldest] >= lag_s * 0.95:
                record(latest, oldest)
                oldest += 1
    solve_s = time.perf_counter() - t1 - marg_s
    for k in range(n):
        if not done[k]:
            record(latest, k)
    return GraphSolution(
        inp.t, p, r, v, b, sig, "isam2" if lag_s is None else "fixed-lag", err0, float("nan"),
        build_s, solve_s, marg_s, sum(s.factors.size() for s in groups),
    )  # fmt: skip


def _union(a: gtsam.Values, b: gtsam.Values) -> gtsam.Values:
    merged = gtsam.Values(a)
    merged.insert(b)
    return merged


def build_factors_for(
    inp: GraphInputs, cfg: GraphConfig, k: int, r_speed: F64, s: object
) -> gtsam.NonlinearFactorGraph:
    """State k's factors with the speed prior centred on ``r_speed[k]`` (incremental solvers)."""
    from pipelines.odometry.graph import StateFactors, state_measurement_factors

    assert isinstance(s, StateFactors)
    g = state_measurement_factors(k, inp, cfg, r_speed[k])
    g.push_back(s.links)  # the prebuilt IMU, VO and current links
    return g


def solve_isam2(inp: GraphInputs, cfg: GraphConfig, *, use_vo: bool = True) -> GraphSolution:
    """iSAM2 over the whole log, one update per keyframe; final smoothed estimate."""
    return _incremental(inp, cfg, use_vo=use_vo, lag_s=None)


def solve_fixed_lag(inp: GraphInputs, cfg: GraphConfig, *, use_vo: bool = True) -> GraphSolution:
    """gtsam's IncrementalFixedLagSmoother; each state is reported as it leaves the window."""
    return _incremental(inp, cfg, use_vo=use_vo, lag_s=cfg.fixed_lag_s)


def _solve_once(
    inp: GraphInputs, cfg: GraphConfig, solver: Solver, *, use_vo: bool, marginals: bool
) -> GraphSolution:
    if solver == "batch":
        return solve_batch(inp, cfg, use_vo=use_vo, marginals=marginals)
    if solver == "isam2":
        return solve_isam2(inp, cfg, use_vo=use_vo)
    return solve_fixed_lag(inp, cfg, use_vo=use_vo)


def solve(
    inp: GraphInputs,
    cfg: GraphConfig,
    solver: Solver,
    *,
    use_vo: bool = True,
    marginals: bool = True,
) -> GraphSolution:
    """Solve with the named solver, then re-solve up to ``cfg.hard_iron_refine_passes`` times
    with the magnetometer's hard iron refined from the solved attitudes and gyro bias
    (:func:`heading.refine_hard_iron`), stopping once a pass corrects by less than
    ``cfg.hard_iron_refine_tol_t``; the timings add up over the solves. ``marginals`` False:
    the batch solver skips the position sigmas (left NaN) where only the means are wanted;
    iSAM2 and the fixed-lag smoother compute theirs regardless."""
    passes = cfg.hard_iron_refine_passes if has_magnetometer(inp.mag) else 0
    sol = _solve_once(inp, cfg, solver, use_vo=use_vo, marginals=marginals and passes == 0)
    total = np.zeros(3)
    timing = np.array([sol.build_s, sol.solve_s, sol.marginals_s])
    n = 1
    for i in range(passes):
        fit = refine_hard_iron(sol.t, sol.r, sol.bias[:, 3:6], inp.mag, inp.b_world, cfg)
        last = i == passes - 1 or float(np.linalg.norm(fit.delta_t)) < cfg.hard_iron_refine_tol_t
        total = total + fit.delta_t
        inp = replace(inp, mag=inp.mag - fit.delta_t)
        sol = _solve_once(inp, cfg, solver, use_vo=use_vo, marginals=marginals and last)
        timing += [sol.build_s, sol.solve_s, sol.marginals_s]
        n += 1
        if last:
            break
    b_s, s_s, m_s = (float(x) for x in timing)
    return replace(
        sol, build_s=b_s, solve_s=s_s, marginals_s=m_s, hard_iron_correction_t=total, n_solves=n
    )
