"""Trajectory plot of an evaluation (matplotlib, Agg): plan view and position error over time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from evo.core.trajectory import PoseTrajectory3D  # noqa: E402

__all__ = ["plot_trajectories"]

_STYLE = {
    "poses": ("tab:blue", 1.6),
    "onboard_odom": ("tab:red", 1.0),
    "vo_only": ("tab:green", 1.0),
    "dead_reckoning": ("tab:orange", 1.0),
}


def plot_trajectories(
    aligned: dict[str, tuple[PoseTrajectory3D, PoseTrajectory3D]],
    gt: PoseTrajectory3D,
    path: Path,
    *,
    title: str = "",
) -> None:
    """Write a PNG: x/y (m, world, origin at the ground truth's start) of ground truth and each
    origin-aligned estimate; horizontal position error (m) against time (s)."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.5))
    p0 = gt.positions_xyz[0]
    g = gt.positions_xyz - p0
    ax0.plot(g[:, 0], g[:, 1], color="k", lw=2.2, label="ground truth")
    for name, (est, ref) in aligned.items():
        col, lw = _STYLE.get(name, ("tab:gray", 1.0))
        e = est.positions_xyz - p0
        ax0.plot(e[:, 0], e[:, 1], color=col, lw=lw, label=name)
        err = np.linalg.norm((est.positions_xyz - ref.positions_xyz)[:, :2], axis=1)
        ax1.plot(est.timestamps, err, color=col, lw=lw, label=name)
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel("x east (m)")
    ax0.set_ylabel("y north (m)")
    ax0.legend(loc="best", fontsize=8)
    ax0.set_title(title)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("horizontal error (m)")
    ax1.set_yscale("log")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
