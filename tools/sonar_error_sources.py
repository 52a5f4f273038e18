"""What the sonar scale's per-keyframe estimate gets wrong, on simulator logs (issue 4).

    .venv/bin/python tools/sonar_error_sources.py LAKE [LAKE ...]

For every log of every lake that holds ``ground_truth`` and the simulator's ``nav2goal.world``
record (so the terrain can be rebuilt), VO is recomputed (the ``vo`` table keeps no points) and
each tracked keyframe's raw estimate (the nearest cone point over the sonar range,
scale.scale_estimate with the stage's default config) is split into four factors whose product
is exactly its error against the true scale (evaluation.true_scales), ``raw / true = dm / r``,
all distances in metres from the true camera pose (the simulator's down camera sits at the
body origin):

- ``vo``: ``dm / tmin``, the nearest cone point's distance (its units times the true baseline)
  over the true range along the cone points' own directions: the pair's triangulation;
- ``cover``: ``tmin / rd``, that over the true nearest terrain in the 30 degree cone (a dense
  cone, 30 rings of 120 rays): terrain the VO has no point on (a rock passing under the robot,
  too close and fast to track), >= 1 but for the dense cone's own sampling;
- ``sampling``: ``rd / rs``, the dense nearest over the simulator's sonar cone (sensors.
  sonar_cone, 49 rays) noise-free: the simulated sensor's own discretisation, always <= 1;
- ``noise``: ``rs / r``, that over the logged reading at the keyframe (interpolated as the
  stage does, scale.sonar_at): the reading's noise (2 cm + 1 % in the simulator).

Printed per log: the factors' percentiles (log-error, %); then the stage's first pass
(scale.smooth_vo_scales over the same raw estimates and unit ratios) as it is and with each
factor removed from every raw estimate (divided out), and how many of its misses (over 5 %)
each removal mends; a miss that no single removal mends needs two, or lies in the unit
ratios that carry the window's estimates (tools/scale_error_sources.py measures those). The
stage's second pass (the graph as the judge) is not run: it needs the solved graph. Measured
2026-12-25 on seeds 61-64 and 71-75: docs/odometry.md, "What the misses are made of".
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))  # scale_error_sources, beside it

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scale_error_sources import recompute_log  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from pipelines.odometry import scale as sc  # noqa: E402
from pipelines.odometry.geometry import R_BC_DOWN  # noqa: E402
from pipelines.sim.raycast import cast_rays_steep  # noqa: E402
from pipelines.sim.sensors import sonar_cone  # noqa: E402
from pipelines.sim.world import World  # noqa: E402
from storage import Lake  # noqa: E402

F64 = NDArray[np.float64]
FACTORS = ("vo", "cover", "sampling", "noise")


def factors(lake: Lake, log_id: str) -> dict[str, Any]:
    """Per keyframe: the four factors' log-errors (n, 4; NaN where not tracked or without an
    estimate), the true scale, the first pass's raw estimates, the unit ratios that carry them
    (bridged, with standard errors) and the tracked flag, all as the stage computes them."""
    meta = json.loads(lake.read("logs").filter(pl.col("log_id") == log_id)["metadata_json"][0])
    world = World.from_metadata(meta)
    lg = recompute_log(lake, log_id)
    prep, s, kf_s, gt, gt_t, gt_p, truth, r = (
        lg.prep, lg.scale_cfg, lg.kf_s, lg.gt, lg.gt_t, lg.gt_p, lg.truth, lg.r
    )  # fmt: skip
    kf = prep.kf
    q = gt.select("qx", "qy", "qz", "qw").to_numpy()
    rot = Slerp(gt_t, Rotation.from_quat(q))(np.clip(kf_s, gt_t[0], gt_t[-1])).as_matrix()
    pos = np.column_stack([np.interp(kf_s, gt_t, gt_p[:, i]) for i in range(3)])
    cone_sim, cone_dense = sonar_cone(s.half_angle_deg), sonar_cone(s.half_angle_deg, 30, 120)
    rho, sig = sc.keyframe_ratio_stats(kf, s.min_shared_tracks)
    tracked = kf.tracked & np.isfinite(truth)
    raw = prep.scale_raw
    out = np.full((len(kf), 4), np.nan)
    for k in np.flatnonzero(tracked & np.isfinite(raw)):
        pts = sc.cone_points(
            sc.cone_points_both_pairs(kf, int(k), rho), np.radians(s.half_angle_deg)
        )
        d = np.linalg.norm(pts, axis=1)
        dirs_w = (pts / d[:, None]) @ R_BC_DOWN.T @ rot[k].T  # camera -> body -> world
        t_pts = cast_rays_steep(world, pos[k], dirs_w, 2 * float(np.max(d)) / truth[k] + 1)
        rs = float(np.min(cast_rays_steep(world, pos[k], cone_sim @ rot[k].T, 20.0)))
        rd = float(np.min(cast_rays_steep(world, pos[k], cone_dense @ rot[k].T, 20.0)))
        tmin = float(np.min(t_pts))
        dm = float(np.min(d)) / truth[k]
        out[k] = np.log([dm / tmin, tmin / rd, rd / rs, rs / r[k]])
    b_rho, b_sig = sc.bridge_outages(kf, rho, sig, s.min_shared_tracks, s.bridge_max_sigma)
    return dict(f=out, truth=truth, raw=raw, rho=b_rho, sig=b_sig, tracked=tracked,
                kf_tracked=kf.tracked, cfg=s)  # fmt: skip


def report(log_id: str, d: dict[str, Any], tol: float = 0.05) -> dict[str, int]:
    """Print the factors' percentiles (``d``: :func:`factors`) and the first pass's misses
    with each factor removed; return the count of misses per the factor whose removal alone
    mends them."""
    f, truth, raw, tracked = d["f"], d["truth"], d["raw"], d["tracked"]
    has = np.all(np.isfinite(f), axis=1)
    print(
        f"\n{log_id}: {int(tracked.sum())} tracked keyframes, {int(has.sum())} with a raw estimate"
    )
    for j, name in enumerate(FACTORS):
        p = np.percentile(100 * f[has, j], [1, 10, 50, 90, 99])
        print(f"  {name:9s} p1 {p[0]:+6.1f}  p10 {p[1]:+5.1f}  p50 {p[2]:+5.1f}"
              f"  p90 {p[3]:+5.1f}  p99 {p[4]:+6.1f} %")  # fmt: skip

    def first_pass(r: F64) -> F64:
        return np.asarray(
            sc.smooth_vo_scales(r, d["rho"], d["sig"], d["kf_tracked"], d["cfg"]) / truth
        )

    def misses(est: F64) -> NDArray[np.bool_]:
        return np.asarray(tracked & ~(np.abs(est - 1) <= tol))

    base = misses(first_pass(raw))
    mended = {}
    for j, name in enumerate(FACTORS):
        m = misses(first_pass(np.where(has, raw * np.exp(-f[:, j]), raw)))
        mended[name] = base & ~m
        print(f"  without {name:9s}: {int(tracked.sum() - m.sum())} within 5 % (first pass: "
              f"{int(tracked.sum() - base.sum())}); mends {int(mended[name].sum())} of its misses")  # fmt: skip
    sonar_side = np.where(has, raw * np.exp(-f[:, 1:].sum(axis=1)), raw)
    m = misses(first_pass(sonar_side))
    print(f"  without cover, sampling and noise: {int(tracked.sum() - m.sum())} within 5 %")
    counts = dict.fromkeys((*FACTORS, "none alone"), 0)
    for k in np.flatnonzero(base):
        names = [n for n in FACTORS if mended[n][k]]
        for n in names or ["none alone"]:
            counts[n] += 1
    print("  first-pass misses mended by removing one factor: "
          + ", ".join(f"{n} {c}" for n, c in counts.items()))  # fmt: skip
    return counts


def main(lakes: list[str]) -> None:
    total: dict[str, int] = {}
    for root in lakes:
        lake = Lake(root)
        for log_id in sorted(set(lake.keys("ground_truth")) & set(lake.keys("frames"))):
            for n, c in report(log_id, factors(lake, log_id)).items():
                total[n] = total.get(n, 0) + c
    print("\nall logs, first-pass misses mended by removing one factor: "
          + ", ".join(f"{n} {c}" for n, c in total.items()))  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
