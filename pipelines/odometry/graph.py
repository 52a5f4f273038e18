"""The factor graph (gtsam): states X(k) Pose3, V(k) world velocity, B(k) IMU bias per keyframe.

Factors, all built-in (no Python CustomFactor):
- first state: Pose3, velocity and bias priors;
- IMU: CombinedImuFactor between consecutive keyframes (bias random walk inside);
- depth: GPSFactor on the position with huge x/y sigmas (a prior on z = -depth);
- magnetometer: AttitudeFactorPose3, world field direction vs measured body direction;
- gravity (optional, off by default): AttitudeFactorPose3, world up vs specific force;
- speed prior: the robot swims at the thrust speed through the water, which moves with a
  current: a state C(k) (world m/s) per keyframe, a random walk between keyframes, and
  ``v_k - c_k = R_k (thrust, 0, 0)`` (BetweenFactorPoint3 of C(k), V(k)) with a loose sigma
  that covers the surge's fast oscillation (the IMU sees it), centred on the solved attitude
  in later passes; the slow walk of C(k) is the steady current. VO segments teach the graph
  the current; outages carry it on (with growing uncertainty) rather than assuming still water.
  ``current_model=False`` gives the older velocity prior with a loose isotropic sigma;
- surge (with ``surge_period_s`` set, surge.py): a periodic water velocity
  ``cos(w t_k) A_k + sin(w t_k) D_k`` (world x/y) joins the current under the speed prior, its
  phasor P(k) = (A_k, D_k) a slow random walk; the factor is linear in V, C and P (gtsam's
  JacobianFactor in a LinearContainerFactor, exact about the zero linearisation point);
- VO: BetweenFactorPose3 of metric body motion (VO translation / sonar scale), robust noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, C, P, V, X
from numpy.typing import NDArray

from pipelines.odometry.config import GraphConfig
from pipelines.odometry.surge import SurgeFit, fit_surge, surge_basis, water_speed_residual

__all__ = [
    "GraphInputs",
    "StateFactors",
    "build_factors",
    "link_factors",
    "state_measurement_factors",
    "preintegrate",
    "imu_params",
    "fast_water_speed_rms",
    "water_speed_sigma",
    "detect_surge",
    "resolve_speed_prior",
]

F64 = NDArray[np.float64]
BoolA = NDArray[np.bool_]


@dataclass(frozen=True)
class GraphInputs:
    """Measurements at n keyframes (times ``t`` in seconds from the log start).

    ``vo_ok[k]`` says a metric relative body motion (``vo_r[k]``, ``vo_t[k]`` metres, in the
    body frame of keyframe k-1) links keyframes k-1 and k. NaN rows mean "no measurement".
    ``init_*`` is the initial estimate (dead reckoning).
    """

    t: F64
    imu_t: F64
    gyro: F64
    accel: F64
    depth: F64
    mag: F64
    accel_kf: F64
    vo_ok: BoolA
    vo_r: F64
    vo_t: F64
    init_r: F64
    init_p: F64
    init_v: F64
    b_world: F64 = field(default_factory=lambda: np.array([0.0, 2.2e-5, -4.2e-5]))

    @property
    def n(self) -> int:
        return int(self.t.shape[0])


@dataclass
class StateFactors:
    """Factors and initial values that enter with state k (what an incremental solver adds)."""

    k: int
    factors: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    pim: gtsam.PreintegratedCombinedMeasurements | None
    #: the non-unary part of ``factors`` (IMU, VO, current random walk)
    links: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)


def fast_water_speed_rms(inp: GraphInputs, thrust_mps: float, window: int = 61) -> float:
    """RMS (m/s) of the fast part of the horizontal water-speed residual ``v - R (u, 0, 0)``
    over VO-tracked keyframes (:func:`surge.water_speed_residual`), its slow part (the
    steady current) a running median over ``window`` tracked keyframes. A surge of amplitude a
    gives about a / sqrt(2); still water the VO's own noise. NaN with fewer than ``window``
    tracked keyframes."""
    r = water_speed_residual(inp.t, inp.vo_ok, inp.vo_t, inp.init_r, thrust_mps, window)
    if r is None:
        return float("nan")
    from scipy.ndimage import median_filter

    fast = r[1] - median_filter(r[1], size=(window, 1), mode="nearest")
    return float(np.sqrt(np.mean(np.sum(fast**2, axis=1))))


def detect_surge(inp: GraphInputs, cfg: GraphConfig) -> SurgeFit | None:
    """The periodic surge in the VO-tracked water-speed residual (:func:`surge.fit_surge`,
    periods within ``cfg.surge_period_range_s``), where it explains at least
    ``cfg.surge_min_explained`` of the residual's variance; None otherwise."""
    r = water_speed_residual(inp.t, inp.vo_ok, inp.vo_t, inp.init_r, cfg.thrust_speed_mps)
    if r is None:
        return None
    fit = fit_surge(r[0], r[1], cfg.surge_period_range_s)
    if fit is None or fit.explained < cfg.surge_min_explained:
        return None
    return fit


def water_speed_sigma(inp: GraphInputs, cfg: GraphConfig, rms: float | None = None) -> float:
    """The speed prior's sigma (m/s): ``cfg.water_speed_sigma_mps``, or with
    ``cfg.water_speed_sigma_auto`` ``water_speed_gain`` x the residual's RMS (``rms``, default
    :func:`fast_water_speed_rms`; the residual is correlated over seconds, so its white-noise
    equivalent is larger than its RMS), between ``water_speed_floor_mps`` and
    ``water_speed_sigma_mps``; the cap where too little VO tracked to measure it."""
    cap = cfg.water_speed_sigma_mps
    if not cfg.water_speed_sigma_auto:
        return cap
    if rms is None:
        rms = fast_water_speed_rms(inp, cfg.thrust_speed_mps)
    if not np.isfinite(rms):
        return cap
    return float(np.clip(cfg.water_speed_gain * rms, cfg.water_speed_floor_mps, cap))


def resolve_speed_prior(
    inp: GraphInputs, cfg: GraphConfig, *, metric_vo: bool = True
) -> tuple[GraphConfig, SurgeFit | None]:
    """``cfg`` with the speed prior fixed for this log: with ``cfg.surge_model`` (and no
    ``surge_period_s`` given) the detected surge's period (:func:`detect_surge`), and the
    water-speed sigma (:func:`water_speed_sigma`) of the residual left after the surge.
    ``metric_vo`` False (the VO's scale itself taken from the speed prior): no detection, as
    the VO's speeds then say nothing about the water's."""
    if not cfg.current_model:
        return cfg, None
    fit = None
    upd: dict[str, float] = {}
    if cfg.surge_model and cfg.surge_period_s is None and metric_vo:
        fit = detect_surge(inp, cfg)
        if fit is not None:
            upd["surge_period_s"] = fit.period_s
    rms = None if fit is None else fit.rms_after
    upd["water_speed_sigma_mps"] = water_speed_sigma(inp, cfg, rms)
    return cfg.model_copy(update=upd), fit


def imu_params(cfg: GraphConfig) -> gtsam.PreintegrationCombinedParams:
    """Preintegration parameters: z-up world (MakeSharedU), noise densities from ``cfg``."""
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(cfg.gravity_mps2)
    i3 = np.eye(3)
    p.setGyroscopeCovariance(i3 * cfg.gyro_sigma**2)
    p.setAccelerometerCovariance(i3 * cfg.accel_sigma**2)
    p.setIntegrationCovariance(i3 * cfg.integration_sigma**2)
    p.setBiasOmegaCovariance(i3 * cfg.gyro_bias_rw**2)
    p.setBiasAccCovariance(i3 * cfg.accel_bias_rw**2)
    return p


def preintegrate(
    params: gtsam.PreintegrationCombinedParams,
    imu_t: F64,
    gyro: F64,
    accel: F64,
    t0: float,
    t1: float,
    bias: gtsam.imuBias.ConstantBias | None = None,
) -> gtsam.PreintegratedCombinedMeasurements:
    """Integrate the IMU over [t0, t1]: each sample holds until the next (zero-order hold)."""
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias or gtsam.imuBias.ConstantBias())
    i = max(int(np.searchsorted(imu_t, t0, side="right")) - 1, 0)
    j = int(np.searchsorted(imu_t, t1, side="left"))
    for s in range(i, max(j, i + 1)):
        a = max(imu_t[s], t0) if s > i else t0
        b = min(imu_t[s + 1], t1) if s + 1 < len(imu_t) else t1
        if b > a:
            pim.integrateMeasurement(accel[s], gyro[s], b - a)
    return pim


def _speed_mean(r: F64, cfg: GraphConfig) -> F64:
    return np.asarray(r @ np.array([cfg.thrust_speed_mps, 0.0, 0.0]), dtype=float)


def _vo_noise(cfg: GraphConfig, trans_m: float) -> gtsam.noiseModel.Base:
    sig = np.array(
        [cfg.vo_rot_sigma_rad] * 3 + [cfg.vo_trans_sigma_m + cfg.vo_trans_frac * trans_m] * 3,
        dtype=float,
    )
    base = gtsam.noiseModel.Diagonal.Sigmas(sig)
    est = (
        gtsam.noiseModel.mEstimator.Huber.Create(cfg.robust_k)
        if cfg.robust == "huber"
        else gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.robust_k)
    )
    return gtsam.noiseModel.Robust.Create(est, base)


def state_measurement_factors(
    k: int, inp: GraphInputs, cfg: GraphConfig, r_speed: F64
) -> gtsam.NonlinearFactorGraph:
    """Unary factors of state k: depth, magnetometer, gravity, speed prior (centred on r_speed)."""
    g = gtsam.NonlinearFactorGraph()
    if np.isfinite(inp.depth[k]):
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e4, 1e4, cfg.depth_sigma_m]))
        g.add(gtsam.GPSFactor(X(k), np.array([0.0, 0.0, -inp.depth[k]]), noise))
    if np.all(np.isfinite(inp.mag[k])) and np.linalg.norm(inp.mag[k]) > 0:
        g.add(
            gtsam.AttitudeFactorPose3(
                X(k),
                gtsam.Unit3(inp.b_world),
                gtsam.noiseModel.Isotropic.Sigma(2, cfg.mag_sigma_rad),
                gtsam.Unit3(inp.mag[k]),
            )
        )
    if cfg.gravity_sigma_rad is not None and np.all(np.isfinite(inp.accel_kf[k])):
        g.add(
            gtsam.AttitudeFactorPose3(
                X(k),
                gtsam.Unit3(np.array([0.0, 0.0, 1.0])),
                gtsam.noiseModel.Isotropic.Sigma(2, cfg.gravity_sigma_rad),
                gtsam.Unit3(inp.accel_kf[k]),
            )
        )
    if cfg.current_model and cfg.surge_period_s:
        # v_k - c_k - cos(w t) A_k - sin(w t) D_k = R_k (u, 0, 0), linear in V, C and P
        m = np.zeros((3, 4))
        cs = surge_basis(inp.t[k : k + 1], cfg.surge_period_s)[0]
        m[0, 0] = m[1, 1] = cs[0]
        m[0, 2] = m[1, 3] = cs[1]
        jf = gtsam.JacobianFactor(
            V(k), np.eye(3), C(k), -np.eye(3), P(k), -m, _speed_mean(r_speed, cfg),
            gtsam.noiseModel.Isotropic.Sigma(3, cfg.water_speed_sigma_mps),
        )  # fmt: skip
        lin = gtsam.Values()
        lin.insert(V(k), np.zeros(3))
        lin.insert(C(k), np.zeros(3))
        lin.insert(P(k), np.zeros(4))
        g.add(gtsam.LinearContainerFactor(jf, lin))
        return g
    if cfg.current_model:
        # ground velocity = water velocity along the nose + current: v_k - c_k = R_k (u, 0, 0)
        g.add(
            gtsam.BetweenFactorPoint3(
                C(k),
                V(k),
                _speed_mean(r_speed, cfg),
                gtsam.noiseModel.Isotropic.Sigma(3, cfg.water_speed_sigma_mps),
            )
        )
        return g
    dt = float(np.median(np.diff(inp.t))) if inp.n > 1 else 1.0
    inflate = np.sqrt(max(cfg.speed_correlation_s / max(dt, 1e-6), 1.0))
    g.add(
        gtsam.PriorFactorVector(
            V(k),
            _speed_mean(r_speed, cfg),
            gtsam.noiseModel.Isotropic.Sigma(3, cfg.speed_sigma_mps * inflate),
        )
    )
    return g


def link_factors(
    k: int, inp: GraphInputs, cfg: GraphConfig, pim: gtsam.PreintegratedCombinedMeasurements,
    use_vo: bool,
) -> gtsam.NonlinearFactorGraph:  # fmt: skip
    """Factors linking state k-1 to k: IMU, VO (where tracked), the current's random walk."""
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim))
    if use_vo and inp.vo_ok[k]:
        rel = gtsam.Pose3(gtsam.Rot3(inp.vo_r[k]), inp.vo_t[k])
        g.add(
            gtsam.BetweenFactorPose3(
                X(k - 1), X(k), rel, _vo_noise(cfg, float(np.linalg.norm(inp.vo_t[k])))
            )
        )
    if cfg.current_model:
        dt = max(float(inp.t[k] - inp.t[k - 1]), 1e-6)
        sig = np.array([cfg.current_rw_mps] * 2 + [cfg.current_rw_vertical_mps]) * np.sqrt(dt)
        g.add(
            gtsam.BetweenFactorPoint3(
                C(k - 1), C(k), np.zeros(3), gtsam.noiseModel.Diagonal.Sigmas(sig)
            )
        )
        if cfg.surge_period_s:
            g.add(
                gtsam.BetweenFactorVector(
                    P(k - 1), P(k), np.zeros(4),
                    gtsam.noiseModel.Isotropic.Sigma(4, cfg.surge_rw_mps * np.sqrt(dt)),
                )
            )  # fmt: skip
    return g


def build_factors(
    inp: GraphInputs,
    cfg: GraphConfig,
    *,
    r_speed: F64 | None = None,
    use_vo: bool = True,
) -> list[StateFactors]:
    """Per-state factor groups (state k brings its unary factors and the links from k-1).

    ``r_speed`` (n, 3, 3): attitudes the speed prior is centred on (default ``inp.init_r``).
    """
    params = imu_params(cfg)
    r_speed = inp.init_r if r_speed is None else r_speed
    out: list[StateFactors] = []
    for k in range(inp.n):
        g = state_measurement_factors(k, inp, cfg, r_speed[k])
        vals = gtsam.Values()
        vals.insert(X(k), gtsam.Pose3(gtsam.Rot3(inp.init_r[k]), inp.init_p[k]))
        vals.insert(V(k), np.asarray(inp.init_v[k], dtype=float))
        vals.insert(B(k), gtsam.imuBias.ConstantBias())
        pim = None
        if k == 0:
            sig = [cfg.prior_rot_sigma_rad] * 3 + [cfg.prior_pos_sigma_m] * 3
            g.add(
                gtsam.PriorFactorPose3(
                    X(0),
                    gtsam.Pose3(gtsam.Rot3(inp.init_r[0]), inp.init_p[0]),
                    gtsam.noiseModel.Diagonal.Sigmas(np.array(sig)),
                )
            )
            g.add(
                gtsam.PriorFactorVector(
                    V(0),
                    np.asarray(inp.init_v[0], dtype=float),
                    gtsam.noiseModel.Isotropic.Sigma(3, cfg.prior_vel_sigma_mps),
                )
            )
            bsig = [cfg.prior_accel_bias_sigma] * 3 + [cfg.prior_gyro_bias_sigma] * 3
            g.add(
                gtsam.PriorFactorConstantBias(
                    B(0),
                    gtsam.imuBias.ConstantBias(),
                    gtsam.noiseModel.Diagonal.Sigmas(np.array(bsig)),
                )
            )
            if cfg.current_model:
                g.add(
                    gtsam.PriorFactorPoint3(
                        C(0), np.zeros(3),
                        gtsam.noiseModel.Diagonal.Sigmas(np.array(
                            [cfg.current_prior_sigma_mps] * 2 + [cfg.current_prior_vertical_mps]
                        )),
                    )
                )  # fmt: skip
                if cfg.surge_period_s:
                    g.add(
                        gtsam.PriorFactorVector(
                            P(0), np.zeros(4),
                            gtsam.noiseModel.Isotropic.Sigma(4, cfg.surge_prior_sigma_mps),
                        )
                    )  # fmt: skip
            links = gtsam.NonlinearFactorGraph()
        else:
            pim = preintegrate(params, inp.imu_t, inp.gyro, inp.accel, inp.t[k - 1], inp.t[k])
            links = link_factors(k, inp, cfg, pim, use_vo)
            g.push_back(links)
        if cfg.current_model:
            vals.insert(C(k), np.zeros(3))
            if cfg.surge_period_s:
                vals.insert(P(k), np.zeros(4))
        out.append(StateFactors(k, g, vals, pim, links))
    return out
