"""Configuration of the odometry stage (validated, frozen; units in field names or docs)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["OdometryConfig", "VOConfig", "ScaleConfig", "GraphConfig", "Solver"]

Solver = Literal["batch", "isam2", "fixed-lag"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class VOConfig(_Frozen):
    """Downward-camera monocular VO (KLT tracks, essential matrix with RANSAC)."""

    max_corners: int = Field(300, ge=10)
    quality_level: float = Field(0.01, gt=0, lt=1)
    #: absolute floor on the corner response (min eigenvalue of the 2x2 gradient matrix, of
    #: the image scaled to [0, 1]); keeps flat sand from yielding "corners" of JPEG noise.
    min_eigenvalue: float = Field(2e-4, ge=0)
    min_distance_px: float = Field(4.0, gt=0)
    min_parallax_px: float = Field(8.0, gt=0)
    max_keyframe_gap_s: float = Field(0.6, gt=0)
    min_tracks: int = Field(40, ge=8)
    min_inliers: int = Field(30, ge=8)
    min_inlier_ratio: float = Field(0.5, ge=0, le=1)
    ransac_threshold_px: float = Field(1.0, gt=0)
    #: with a gyro prior, the pose cheirality picks (gyro rotation or its twin) may differ from
    #: the gyro by at most this, else the pair is untracked
    max_rotation_disagreement_deg: float = Field(2.0, gt=0)
    #: correct the gyro for its bias (from a VO-free batch solve) before using it as the VO's
    #: rotation prior (run.py gyro_bias_presolve)
    gyro_bias_presolve: bool = True
    #: integrate the gyro for the rotation prior with the rate allowed to jump at the logged
    #: commands that changed a class (prepare.gyro_rotation ``jumps``; the simulator's pitch
    #: rate does, and the trapezoid spread each jump over a 10 ms sample interval)
    rate_jumps_at_commands: bool = True
    presolve_step_s: float = Field(1.0, gt=0)
    #: with a gyro prior, refine the translation direction to the least Cauchy-robust Sampson
    #: distance with this scale (px; vo.refine_translation); 0: the algebraic fit alone. On
    #: eight 10-minute surge logs the sonar scale within 5 % went from 98.77 % to 99.39 % of
    #: tracked keyframes (Huber 0.25 px 99.38 %, no robust loss 98.96 %, Cauchy 0.25 px 99.23 %)
    translation_refine_px: float = Field(0.5, ge=0)
    #: keyframes of the known-rotation bundle adjustment each tracked pair is re-solved in
    #: (bundle.py; centred where its linked run allows); below 3 (the default): the two-view
    #: pairs alone. Opt-in: on eleven 10-minute surge logs a window of 5 brought single
    #: pairs' sonar estimates nearer the truth but left the smoothed scale within 5 % where
    #: it was (15,281 against 15,276 of 15,339 tracked keyframes; 4 and 7 keyframes: 15,274 /
    #: 15,275), docs/odometry.md "A windowed bundle adjustment"; it costs 9-11 s a log
    bundle_window: int = Field(0, ge=0)
    #: the bundle adjustment's Cauchy scale on the reprojection error (px)
    bundle_cauchy_px: float = Field(1.0, gt=0)
    #: recompute VO even where the lake already holds a `vo` partition for the log
    force: bool = False


class ScaleConfig(_Frozen):
    """Sonar scale s = statistic of |p| over the cone / r (units per metre), per keyframe, then
    smoothed over ``horizon`` estimates carried into one unit (scale.py)."""

    half_angle_deg: float = Field(30.0, gt=0, lt=90)
    min_cone_points: int = Field(5, ge=1)
    #: 'paper': mean |p| of cone points, as the paper; 'nearest': a low percentile of |p|,
    #: matching a sonar that returns the nearest terrain in the cone (see scale.py).
    estimator: Literal["paper", "nearest"] = "nearest"
    nearest_percentile: float = Field(0.0, ge=0, le=100)
    #: a keyframe takes the sonar range interpolated between readings at most this far away
    max_sonar_gap_s: float = Field(0.15, gt=0)
    #: estimate at keyframe k from the points of pairs k and k+1 (both see keyframe k)
    both_pairs: bool = True
    #: tracks shared by consecutive pairs needed for their unit ratio (scale.pair_ratios)
    min_shared_tracks: int = Field(10, ge=3)
    #: estimates smoothed over, each carried into the keyframe's unit through the pairs' unit
    #: ratios: the paper's H = 10 (1: none)
    horizon: int = Field(10, ge=1)
    #: 'mean' (the paper's), 'median' or 'shorth' (robust, scale.smooth_scales)
    statistic: Literal["mean", "median", "shorth"] = "mean"
    #: log-distance (about a fraction) from a robust location (the shorth, or the rejection's
    #: lowest cluster) within which an estimate supports it
    inlier_tol: float = Field(0.04, gt=0)
    #: fewer supporting estimates in the window: no scale for that keyframe (NaN, speed prior)
    min_support: int = Field(1, ge=1)
    #: before smoothing, drop the estimates further than ``reject_tol`` (log) from a one-sided
    #: reference over the ``reject_window`` nearest carried estimates (``reject_reference``;
    #: scale.consistent_estimates; 0: keep all): the sonar ranging on terrain that carries no
    #: VO point spoils 10-20 keyframes in a row, too many for a window of 10, and always too
    #: high. Within 5 % of the true scale on 99.2 / 97.2 / 99.7 / 97.2 % of tracked keyframes
    #: (10-minute surge seeds 8, 6, 1, 2; 5-minute seeds 5, 3, 4: 98.8 / 99.4 / 97.8 %),
    #: against 97.3 / 92.2 / 94.9 / 86.6 % (91.8 / 96.3 / 92.8 %) with the shorth of 10 and no
    #: rejection (and the older gyro integration); ATE 0.38 / 0.42 / 0.63 / 0.48 % of distance
    reject_window: int = Field(30, ge=0)
    reject_tol: float = Field(0.05, gt=0)
    reject_min_support: int = Field(3, ge=1)
    #: the rejection's reference: 'lowest' (the lowest cluster holding a third) or 'one-sided'
    #: (the likeliest location under clean estimates 3 % apart, 30 % spoiled high, 5 % low;
    #: scale._one_sided_location). Within 5 %: 99.49 % against 99.39 % on the eight surge logs
    #: above, 99.36 % against 99.22 % on four held-out ones (seeds 3, 4, 5, 13)
    reject_reference: Literal["lowest", "one-sided"] = "one-sided"
    #: then keep only the estimates within ``reject_tol`` of the level the last ``level_ref``
    #: kept estimates held, followed forwards and backwards along each linked run
    #: (scale.level_consistent; 0: off); a longer break than ``level_persist`` is a new level.
    #: Seed 2: 98.9 % within 5 % (97.2 % without); seeds 1, 6, 8 and the held-out 9, 10
    #: unchanged (99.7 / 97.2 / 99.2 / 97.0 / 97.0 %)
    level_ref: int = Field(20, ge=0)
    level_persist: int = Field(40, ge=1)
    #: the unit ratios' errors, as a multiple of their standard error, that widen the level's
    #: tolerance across each link (0: a fixed tolerance)
    level_sigma_gain: float = Field(6.0, ge=0)
    #: link the linked runs on both sides of a VO outage through the tracks that survive it
    #: (scale.bridge_outages: the unit ratio from the rigid distances between those tracks'
    #: points in the two pairs), where that ratio's standard error is at most
    #: ``bridge_max_sigma`` (log); 0: no links across outages
    bridge_max_sigma: float = Field(0.02, ge=0)
    #: after the factor graph, the sonar scale again with the graph's fused scale as the judge
    #: of the unit ratios and of valid sonar estimates (scale.graph_referenced_scales), and the
    #: graph solved again with it. Within 5 %: 99.78 % against 99.59 % of the tracked
    #: keyframes of eighteen 10-minute surge logs (docs/odometry.md)
    graph_reference: bool = True
    #: a unit ratio further than this (log) from the graph's takes the graph's
    graph_link_tol: float = Field(0.02, gt=0)
    #: a sonar estimate within this (log) of the graph's scale is valid
    graph_gate_tol: float = Field(0.06, gt=0)
    #: the graph's scale as reference: the median of this many carried estimates
    graph_ref_window: int = Field(10, ge=1)
    #: in the second pass, a tracked pair whose VO direction implies a vertical motion over
    #: the graph's displacement further than this many sigmas of a depth difference (the
    #: depth sensor's noise measured from its samples, depth_check.depth_noise) from the depth
    #: sensor's is untracked: the direction invented motion (depth_check.py,
    #: docs/odometry.md); 0: no check. On sixteen 10-minute surge logs it untracked 0-6 pairs
    #: a log and the APE fell by 3-20 % on seven of them (0.102 -> 0.099 % of the distance on
    #: average); the sonar scale within 5 % moved inside its noise (99.78 -> 99.82 % of
    #: eighteen logs' tracked keyframes, 99.82 -> 99.80 % on four fresh ones)
    depth_check_sigmas: float = Field(4.0, ge=0)
    #: the check's least tolerance (m)
    depth_check_m: float = Field(0.01, ge=0)
    #: where more than this share of the tracked pairs (and more than 10) fails the check, the
    #: disagreement is systematic (a down camera mounted otherwise than `R_BC_DOWN`, a lagging
    #: depth sensor), not broken pairs: nothing is untracked and the stage says so (the
    #: simulator's logs: at most 0.4 %)
    depth_check_max_frac: float = Field(0.05, ge=0, le=1)


class GraphConfig(_Frozen):
    """Noise models of the factor graph (sigmas in SI units, 1-sigma)."""

    thrust_speed_mps: float = Field(0.41, ge=0)
    #: estimate the steady water current (a slow random-walk state) under the speed prior
    #: (graph.py); the surge's fast oscillation stays in the loose water-speed sigma. ATE on
    #: 10-minute surge logs (seeds 1, 2, 6): 0.70 / 0.34 / 0.63 % of the distance, against
    #: 0.43 / 0.56 / 1.10 % without the current state (False), whose still-water assumption
    #: turns the steady current into drift through long VO outages
    current_model: bool = True
    #: sigma of the speed prior (water speed along the nose vs the thrust); with
    #: water_speed_sigma_auto this is its cap
    water_speed_sigma_mps: float = Field(0.5, gt=0)
    #: measure the fast water motion (the surge) the speed prior must cover from the VO-tracked
    #: stretches (graph.water_speed_sigma): still water gets the floor, a surge the cap. On a
    #: 5-minute sandy log (long VO outages): ATE 0.51 % vs 0.72 % of the distance and a top
    #: speed of 0.423 m/s vs 0.466 (true 0.41); surge logs are unchanged (measured 0.30-0.34
    #: m/s RMS: the cap)
    water_speed_sigma_auto: bool = True
    water_speed_floor_mps: float = Field(0.05, gt=0)
    water_speed_gain: float = Field(2.0, gt=0)
    #: model a periodic surge (wave orbital velocity) under the speed prior where the
    #: VO-tracked water-speed residual holds one (graph.detect_surge, surge.py)
    surge_model: bool = True
    #: the surge's period (s) the graph models; None: detected per log (with surge_model)
    surge_period_s: float | None = Field(None, gt=0)
    surge_period_range_s: tuple[float, float] = (3.0, 30.0)
    #: the least fraction of the residual's variance the sinusoid must explain
    surge_min_explained: float = Field(0.5, ge=0, le=1)
    #: random walk of the surge's phasor (its cos and sin amplitudes), m/s per sqrt(s)
    surge_rw_mps: float = Field(1e-3, gt=0)
    surge_prior_sigma_mps: float = Field(1.0, gt=0)
    current_rw_mps: float = Field(3e-4, gt=0, description="m/s per sqrt(s), horizontal")
    current_rw_vertical_mps: float = Field(0.01, gt=0, description="m/s per sqrt(s)")
    current_prior_sigma_mps: float = Field(0.1, gt=0)
    current_prior_vertical_mps: float = Field(0.05, gt=0)
    speed_sigma_mps: float = Field(0.35, gt=0)
    #: the current is smooth, so the speed prior's error is correlated over about this long;
    #: each keyframe's prior sigma is inflated by sqrt(correlation / keyframe interval) so that
    #: a correlation time's worth of keyframes carries one speed_sigma of information
    speed_correlation_s: float = Field(2.0, ge=0)
    depth_sigma_m: float = Field(0.02, gt=0)
    mag_sigma_rad: float = Field(0.05, gt=0)
    #: optional attitude factor from the accelerometer's direction; off by default: the IMU
    #: factor already uses gravity, and motion accelerations bias the accelerometer bias
    gravity_sigma_rad: float | None = Field(None, gt=0)
    #: the VO rotation is the gyro's (vo.py), which the IMU factor already holds: keep it weak
    vo_rot_sigma_rad: float = Field(0.05, gt=0)
    #: VO translation sigma = vo_trans_sigma_m + vo_trans_frac * |t| (per-pair sonar scale and
    #: direction errors, measured about 2 % and 1.2 deg at the median on simulator logs)
    vo_trans_sigma_m: float = Field(0.005, gt=0)
    vo_trans_frac: float = Field(0.04, ge=0)
    robust: Literal["huber", "cauchy"] = "huber"
    robust_k: float = Field(1.345, gt=0)
    #: IMU noise: about twice the simulator's sensor (nav2goal.robot.noise_json); a looser IMU
    #: (2e-2 m/s^2/sqrt(Hz)) let the speed prior drag the outages: ATE 1.36 % vs 0.52 % of the
    #: distance on a 10-minute surge log
    gyro_sigma: float = Field(6e-4, gt=0, description="rad/s/sqrt(Hz)")
    accel_sigma: float = Field(4e-3, gt=0, description="m/s^2/sqrt(Hz)")
    gyro_bias_rw: float = Field(4e-5, gt=0, description="rad/s^2/sqrt(Hz)")
    accel_bias_rw: float = Field(4e-4, gt=0, description="m/s^3/sqrt(Hz)")
    #: integration sigma; 1e-4 (variance 1e-8) makes long graphs indeterminant (measured.md)
    integration_sigma: float = Field(1e-2, gt=0)
    prior_pos_sigma_m: float = Field(1e-3, gt=0)
    prior_rot_sigma_rad: float = Field(0.05, gt=0)
    prior_vel_sigma_mps: float = Field(0.5, gt=0)
    prior_gyro_bias_sigma: float = Field(0.01, gt=0)
    prior_accel_bias_sigma: float = Field(0.1, gt=0)
    #: solves with the speed prior re-centred on the solved attitudes (>= 1)
    speed_prior_passes: int = Field(2, ge=1)
    fixed_lag_s: float = Field(20.0, gt=0)
    #: magnetometer hard-iron offset (tesla, body); None: from log metadata, else estimated
    hard_iron_t: tuple[float, float, float] | None = None
    #: re-solves with the hard iron refined from the solved attitudes and the gyro
    #: (heading.refine_hard_iron; 0: off). 10-minute surge logs, seeds 1 / 2 / 6 / 8 / 9 / 10
    #: (`nav2goal odometry`, `odometry-eval`): the calibration's 0.2-0.9 uT error falls to
    #: 0.01-0.05 uT, heading RMS 0.63 -> 0.15 deg (seed 9); ATE 0.63 / 0.54 / 0.42 / 0.38 /
    #: 0.56 / 1.53 % -> 0.56 / 0.49 / 0.70 / 0.37 / 0.85 / 0.63 % of the distance (6 and 9 lose
    #: a heading error that happened to offset an outage's drift: with the simulator's true
    #: offset seed 9 is 0.90 %)
    hard_iron_refine_passes: int = Field(2, ge=0)
    #: stop refining once a pass corrects by less than this (tesla; 30 nT is about 0.08 deg)
    hard_iron_refine_tol_t: float = Field(3e-8, ge=0)
    #: prior sigma of the refinement (tesla per axis) about the calibration
    hard_iron_prior_sigma_t: float = Field(2e-6, gt=0)
    earth_field_t: tuple[float, float, float] = (0.0, 2.2e-5, -4.2e-5)
    gravity_mps2: float = Field(9.80665, gt=0)


class OdometryConfig(_Frozen):
    """Everything `run_odometry` needs besides the lake and the log."""

    solver: Solver = "batch"
    rate_hz: float = Field(10.0, gt=0, description="rate of the kind='rate' poses")
    vo: VOConfig = VOConfig()
    scale: ScaleConfig = ScaleConfig()
    graph: GraphConfig = GraphConfig()
    use_vo: bool = True

    @model_validator(mode="after")
    def _check(self) -> OdometryConfig:
        if self.vo.min_inliers > self.vo.max_corners:
            raise ValueError(
                f"vo.min_inliers={self.vo.min_inliers} exceeds vo.max_corners={self.vo.max_corners}"
            )
        return self
