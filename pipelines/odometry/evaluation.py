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
from pipelines.odometry.prepare import gyro_rotation

__all__ = ["TrajectoryMetrics", "trajectory", "evaluate", "vo_only_track"]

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
    if dist > 1.5 * rpe_delta_m:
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
