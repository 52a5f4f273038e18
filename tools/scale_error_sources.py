"""Where the sonar scale's error comes from, on simulator logs with ground truth (issue 4).

    .venv/bin/python tools/scale_error_sources.py LAKE [LAKE ...]

For every log of every lake (each must hold ``ground_truth``: simulated logs), VO is recomputed
(the stored ``vo`` table keeps no points) and the sonar scale's first pass (scale.vo_scales; the
stage's second pass, scale.graph_referenced_scales, needs the solved graph and is not run here) is
scored against the true scale of each tracked keyframe pair (evaluation.true_scales). Then its
smoothing (scale.smooth_vo_scales) is run again on the same estimates with the VO's unit ratios
(scale.pair_ratio_stats: how the units of neighbouring pairs are related, the chain every
smoothing window is carried along, with the links across VO outages, scale.bridge_outages)
replaced by their true values: all of them, or only those more than 0.5 % off (every link
across an outage made true in both). The gap between the rows is what the ratios cost. The
ratio errors are also set against the gyro's rotation error of the pair (the rotation the VO
takes from the gyro): a rotation error about an image axis moves every track alike, which the
two-view geometry reads as parallax, so it scales the pair's depths.

Columns: ``within``: tracked keyframes within 5 % (pipeline / true ratios / only the ratios
off by > 0.5 % made true); ``ratio err``: median |log ratio error|, share > 0.5 % and > 1 %;
``rot``: correlation of the ratio error with the change of the rotation-induced parallax
fraction between the two pairs, and the share > 1 % left once that part is regressed out.
Measured 2026-12-17 on the eight 10-minute surge logs (seeds 1, 2, 6, 8, 9, 10, 11, 12): see
issue 4's note.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from pipelines.odometry import scale as sc  # noqa: E402
from pipelines.odometry.config import OdometryConfig, ScaleConfig  # noqa: E402
from pipelines.odometry.evaluation import true_scales  # noqa: E402
from pipelines.odometry.geometry import R_BC_DOWN  # noqa: E402
from pipelines.odometry.run import PreparedLog, _ns_to_s, prepare_log  # noqa: E402
from pipelines.odometry.vo import VOKeyframes  # noqa: E402
from storage import Lake  # noqa: E402

F64 = NDArray[np.float64]


def within(est: F64, truth: F64, tracked: NDArray[np.bool_], tol: float = 0.05) -> float:
    """Share of the tracked keyframes (with a true scale) whose estimate is within ``tol``."""
    tr = tracked & np.isfinite(truth)
    return float(np.sum(np.abs(est[tr] / truth[tr] - 1) <= tol)) / max(int(tr.sum()), 1)


def rotation_parallax(kf: VOKeyframes, kf_s: F64, gt_t: F64, gt_q: F64, gt_p: F64, r: F64) -> F64:
    """Per pair: the parallax fraction the VO's rotation error fakes (rotation error about the
    image axes, across the translation direction, times depth over the true baseline; depth
    taken as the sonar range ``r``). NaN where untracked."""
    rot = Slerp(gt_t, Rotation.from_quat(gt_q[:, [1, 2, 3, 0]]))(np.clip(kf_s, gt_t[0], gt_t[-1]))
    rw = rot.as_matrix()
    pw = np.column_stack([np.interp(kf_s, gt_t, gt_p[:, i]) for i in range(3)])
    out = np.full(len(kf), np.nan)
    for k in np.flatnonzero(kf.tracked[1:]) + 1:
        r_true = R_BC_DOWN.T @ rw[k - 1].T @ rw[k] @ R_BC_DOWN  # camera k in camera k-1
        err = cv2.Rodrigues(r_true.T @ kf.r_cam[k])[0].ravel()
        base = float(np.linalg.norm(pw[k] - pw[k - 1]))
        th = kf.t_cam[k] / np.linalg.norm(kf.t_cam[k])
        out[k] = (err[1] * th[0] - err[0] * th[1]) * r[k] / max(base, 1e-9)
    return out


@dataclass(frozen=True)
class RecomputedLog:
    """A simulated log's VO recomputed as the stage does (default config, ``force``), with its
    ground truth and the sonar range at each keyframe (interpolated as the stage does)."""

    prep: PreparedLog
    scale_cfg: ScaleConfig
    kf_s: F64  # keyframe times, s since the first IMU sample
    gt: pl.DataFrame
    gt_t: F64  # ground-truth times, s
    gt_p: F64  # ground-truth positions (n, 3), world metres
    truth: F64  # true scale per keyframe pair, 1/m (evaluation.true_scales)
    r: F64  # sonar range at each keyframe, m (NaN without a valid reading)


def recompute_log(lake: Lake, log_id: str) -> RecomputedLog:
    """VO, ground truth and sonar of one log, as both tools here need them."""
    cfg = OdometryConfig()
    cfg = cfg.model_copy(update={"vo": cfg.vo.model_copy(update={"force": True})})
    prep = prepare_log(lake, log_id, cfg)
    kf_s = _ns_to_s(prep.kf.t_ns, prep.t0)
    gt = lake.read("ground_truth", log_id)
    gt_t = _ns_to_s(gt["t_ns"].to_numpy(), prep.t0)
    gt_p = gt.select("x", "y", "z").to_numpy()
    son = lake.read("sonar", log_id)
    ok = son["valid"].to_numpy() & np.isfinite(son["range_m"].to_numpy())
    r = sc.sonar_at(kf_s, _ns_to_s(son["t_ns"].to_numpy(), prep.t0)[ok],
                    son["range_m"].to_numpy()[ok], cfg.scale.max_sonar_gap_s)  # fmt: skip
    return RecomputedLog(prep, cfg.scale, kf_s, gt, gt_t, gt_p, true_scales(kf_s, gt_t, gt_p), r)


def log_report(lake: Lake, log_id: str) -> list[float]:
    lg = recompute_log(lake, log_id)
    prep, s, kf_s, gt, gt_t, gt_p, truth, r = (
        lg.prep, lg.scale_cfg, lg.kf_s, lg.gt, lg.gt_t, lg.gt_p, lg.truth, lg.r
    )  # fmt: skip
    kf = prep.kf
    rho, sig = sc.keyframe_ratio_stats(kf, s.min_shared_tracks)  # as scale.vo_scales
    raw = prep.scale_raw  # the pipeline's own estimates, before smoothing
    rho_true = np.where(np.isfinite(rho), np.r_[np.nan, truth[1:] / truth[:-1]], np.nan)
    err = np.log(rho) - np.log(rho_true)
    big = np.abs(err) > 0.005
    # the links across outages as the pipeline makes them, each made true too: a bridge's
    # true ratio is between the tracked pairs on both sides (the untracked ones carry 1)
    b_rho, b_sig = sc.bridge_outages(kf, rho, sig, s.min_shared_tracks, s.bridge_max_sigma)
    last = np.maximum.accumulate(np.where(kf.tracked, np.arange(len(kf)), 0))
    prev = np.r_[0, last[:-1]]
    b_true = np.where(kf.tracked, truth / truth[prev], 1.0)
    b_true = np.where(np.isfinite(b_rho) & np.isnan(rho), b_true, rho_true)
    b_big = big | np.isnan(rho)
    rows = [within(prep.scale_est, truth, kf.tracked)] + [
        within(sc.smooth_vo_scales(raw, ratios, b_sig, kf.tracked, s), truth, kf.tracked)
        for ratios in (b_true, np.where(b_big, b_true, b_rho))
    ]
    q = rotation_parallax(kf, kf_s, gt_t, gt.select("qw", "qx", "qy", "qz").to_numpy(), gt_p, r)
    dq = np.r_[np.nan, np.diff(q)]
    f = np.isfinite(err) & np.isfinite(dq)
    e = err[f]
    coef = float(np.dot(dq[f], e) / max(float(np.dot(dq[f], dq[f])), 1e-30))
    rest = e - coef * dq[f]
    rows += [
        float(np.median(np.abs(e))), float(np.mean(np.abs(e) > 0.005)),
        float(np.mean(np.abs(e) > 0.01)), float(np.corrcoef(e, dq[f])[0, 1]),
        float(np.mean(np.abs(rest) > 0.01)), float(int((kf.tracked & np.isfinite(truth)).sum())),
    ]  # fmt: skip
    return rows


def main(lakes: list[str]) -> None:
    head = ("log", "tracked", "within pipe/true/>0.5%", "ratio err med / >0.5% / >1%",
            "rot corr / >1% left")  # fmt: skip
    print(" | ".join(head))
    for root in lakes:
        lake = Lake(root)
        for log_id in sorted(set(lake.keys("ground_truth")) & set(lake.keys("frames"))):
            v = log_report(lake, log_id)
            print(f"{log_id} | {int(v[8])} | {v[0]:.2%} / {v[1]:.2%} / {v[2]:.2%} | "
                  f"{v[3]:.2%} / {v[4]:.1%} / {v[5]:.1%} | {v[6]:.2f} / {v[7]:.1%}", flush=True)  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
