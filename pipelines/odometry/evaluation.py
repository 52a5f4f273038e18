"""Trajectory evaluation against ground truth with evo (APE and RPE), pure: arrays in, numbers out.

Baselines built from the same inputs the graph gets:
- ``vo_only``: the scaled VO motions chained (VO rotation and metric translation, body frame of
  the previous keyframe); where VO is not tracked the gyro's rotation and no translation; the
  first attitude is the graph's initial one (TRIAD of accelerometer and magnetometer).
- ``dead_reckoning``: TRIAD attitude, the thrust speed along the nose, depth for z (the graph's
  initial estimate; the same idea as the robot's onboard filter, but offline).

Alignment: none is fitted. Every trajectory's heading and z are absolute (magnetometer,
pressure) and its horizontal origin is its own start, so each is shifted horizontally to start
where the ground truth does at its first associated stamp ("origin" alignment). No rotation or
scale is fitted: either would hide heading or scale errors the stage is accountable for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from evo.core import metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit
from numpy.typing import NDArray

from pipelines.odometry.geometry import quat_from_matrix
from pipelines.odometry.prepare import gyro_rotation, interp_rows

__all__ = [
    "ScaleAccuracy",
    "TrajectoryMetrics",
    "poses_scale",
    "scale_accuracy",
    "trajectory",
    "evaluate",
    "vo_only_track",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class TrajectoryMetrics:
    """One estimate vs ground truth (metres unless named): APE of the position (origin
    aligned), RPE of the translation over ``rpe_delta_m`` of travelled distance, depth RMSE."""

    name: str
    n: int
    distance_m: float
    ape_rmse_m: float
    ape_pct_distance: float
    ape_max_m: float
    rpe_rmse_m: float
    rpe_delta_m: float
    depth_rmse_m: float

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def trajectory(t_s: F64, xyz: F64, quat_wxyz: F64, name: str) -> PoseTrajectory3D:
    """An evo trajectory (timestamps in seconds)."""
    return PoseTrajectory3D(
        positions_xyz=np.asarray(xyz, dtype=float),
        orientations_quat_wxyz=np.asarray(quat_wxyz, dtype=float),
        timestamps=np.asarray(t_s, dtype=float),
        meta={"name": name},
    )


def evaluate(
    est: PoseTrajectory3D,
    ref: PoseTrajectory3D,
    name: str,
    *,
    max_diff_s: float = 0.011,
    rpe_delta_m: float = 10.0,
) -> tuple[TrajectoryMetrics, PoseTrajectory3D, PoseTrajectory3D]:
    """APE/RPE of ``est`` against ``ref`` after nearest-time association and origin alignment.

    Returns the metrics and the associated (aligned estimate, reference) pair for plotting.
    """
    ref_a, est_a = sync.associate_trajectories(ref, est, max_diff=max_diff_s)
    shift = ref_a.positions_xyz[0] - est_a.positions_xyz[0]
    shift[2] = 0.0
    shift_se3 = np.eye(4)
    shift_se3[:3, 3] = shift
    est_a.transform(shift_se3)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref_a, est_a))
    dist = float(ref_a.distances[-1]) if ref_a.num_poses > 1 else 0.0
    rpe_rmse = float("nan")
    # evo pairs poses rpe_delta_m apart along the estimate's path: a still estimate (VO-only
    # where VO never tracked) has none, and its RPE stays NaN
    est_dist = float(est_a.distances[-1]) if est_a.num_poses > 1 else 0.0
    if min(dist, est_dist) > 1.5 * rpe_delta_m:
        rpe = metrics.RPE(
            metrics.PoseRelation.translation_part,
            delta=rpe_delta_m,
            delta_unit=Unit.meters,
            all_pairs=False,
        )
        rpe.process_data((ref_a, est_a))
        rpe_rmse = float(rpe.get_statistic(metrics.StatisticsType.rmse))
    dz = est_a.positions_xyz[:, 2] - ref_a.positions_xyz[:, 2]
    rmse = float(ape.get_statistic(metrics.StatisticsType.rmse))
    m = TrajectoryMetrics(
        name=name,
        n=int(ref_a.num_poses),
        distance_m=dist,
        ape_rmse_m=rmse,
        ape_pct_distance=100.0 * rmse / dist if dist > 0 else float("nan"),
        ape_max_m=float(ape.get_statistic(metrics.StatisticsType.max)),
        rpe_rmse_m=rpe_rmse,
        rpe_delta_m=rpe_delta_m,
        depth_rmse_m=float(np.sqrt(np.mean(dz**2))),
    )
    return m, est_a, ref_a


def vo_only_track(
    t: F64,
    vo_ok: NDArray[np.bool_],
    vo_r: F64,
    vo_t: F64,
    r0: F64,
    imu_t: F64,
    gyro: F64,
) -> tuple[F64, F64]:
    """Chain metric VO motions (body frame of keyframe k-1) from attitude ``r0`` at the origin;
    untracked links take the gyro rotation and no translation. Returns (p (n, 3), quat wxyz)."""
    n = len(t)
    p = np.zeros((n, 3))
    r = np.zeros((n, 3, 3))
    r[0] = r0
    for k in range(1, n):
        if vo_ok[k]:
            p[k] = p[k - 1] + r[k - 1] @ vo_t[k]
            r[k] = r[k - 1] @ vo_r[k]
        else:
            p[k] = p[k - 1]
            r[k] = r[k - 1] @ gyro_rotation(imu_t, gyro, float(t[k - 1]), float(t[k]))
    return p, quat_from_matrix(r)


@dataclass(frozen=True)
class ScaleAccuracy:
    """Per-keyframe VO scale against the truth over the tracked keyframes of one log.

    The true scale of pair k is ``1 / |c_k - c_{k-1}|`` (units per metre: each pair's unit is
    its own baseline, vo.py), ``c`` the true camera position at the keyframe times (the body
    origin: docs/conventions.md puts the cameras there). Error = ``s_est / s_true - 1``.
    ``within_5pct_all``: fraction of the tracked keyframes whose estimate is within 5 % (a
    keyframe without an estimate counts as not within); ``within_5pct_estimated``: the same
    over the keyframes with an estimate; ``estimated_frac``: tracked keyframes with one.
    Median and 95th percentile of |error| are over the keyframes with an estimate.
    """

    n_tracked: int
    n_estimated: int
    estimated_frac: float
    within_5pct_all: float
    within_5pct_estimated: float
    abs_err_median: float
    abs_err_p95: float
    source: str = "sonar"

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _pair_scales(units: F64 | float, kf_t_s: F64, traj_t_s: F64, traj_p: F64) -> F64:
    """``units`` over each keyframe pair's displacement k-1 -> k along a trajectory (positions
    linear between its samples; times in s, world metres); row 0 NaN, NaN where it stood."""
    c = interp_rows(kf_t_s, traj_t_s, traj_p, max_gap_s=np.inf)
    base = np.r_[np.nan, np.linalg.norm(np.diff(c, axis=0), axis=1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        out: F64 = np.where(base > 0, units / base, np.nan)
    return out


def true_scales(kf_t_s: F64, gt_t_s: F64, gt_p: F64) -> F64:
    """1 / true baseline (1/m) of each keyframe pair k-1 -> k (row 0 NaN); positions linear
    between ground-truth samples (times in s, positions world metres)."""
    return _pair_scales(1.0, kf_t_s, gt_t_s, gt_p)


def poses_scale(kf_t_s: F64, t_cam: F64, poses_t_s: F64, poses_p: F64) -> F64:
    """Scale (units per metre) of each keyframe pair that the smoothed poses imply: the pair's
    VO translation (``t_cam``, its units) over the poses' displacement between its keyframes,
    positions linear between the poses (times in s, world metres); row 0 NaN."""
    units = np.asarray(np.linalg.norm(t_cam, axis=1), dtype=np.float64)
    return _pair_scales(units, kf_t_s, poses_t_s, poses_p)


def scale_accuracy(
    kf_t_s: F64,
    tracked: NDArray[np.bool_],
    scale_est: F64,
    gt_t_s: F64,
    gt_p: F64,
    *,
    tol: float = 0.05,
    source: str = "sonar",
) -> ScaleAccuracy:
    """How well ``scale_est`` (units per metre, per keyframe) matches the true scale wherever
    VO tracked (see :class:`ScaleAccuracy`)."""
    truth = true_scales(kf_t_s, gt_t_s, gt_p)
    tr = np.asarray(tracked, bool) & np.isfinite(truth)
    est = np.asarray(scale_est, dtype=float)
    has = tr & np.isfinite(est) & (est > 0)
    err = np.abs(est[has] / truth[has] - 1.0)
    n_tr, n_est = int(tr.sum()), int(has.sum())
    nan = float("nan")
    return ScaleAccuracy(
        n_tracked=n_tr,
        n_estimated=n_est,
        estimated_frac=n_est / n_tr if n_tr else nan,
        within_5pct_all=float(np.sum(err <= tol)) / n_tr if n_tr else nan,
        within_5pct_estimated=float(np.mean(err <= tol)) if n_est else nan,
        abs_err_median=float(np.median(err)) if n_est else nan,
        abs_err_p95=float(np.percentile(err, 95)) if n_est else nan,
        source=source,
    )
