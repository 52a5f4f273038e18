"""The odometry stage's one I/O module: read a log's tables, run VO, scale and the graph,
write ``vo`` and ``poses``. Everything else in the package is pure."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipelines.odometry.config import OdometryConfig
from pipelines.odometry.errors import OdometryError
from pipelines.odometry.geometry import R_BC_DOWN, matrix_from_quat, quat_from_matrix
from pipelines.odometry.graph import GraphInputs
from pipelines.odometry.prepare import (
    dead_reckoning,
    gyro_rotation,
    hard_iron_circle_fit,
    interp_rows,
    interpolate_states,
)
from pipelines.odometry.scale import scale_estimate, smooth_scales
from pipelines.odometry.solvers import GraphSolution, solve
from pipelines.odometry.vo import VisualOdometry, VOKeyframes, decode_gray
from pipelines.version import PIPELINE_VERSION
from storage import Lake

__all__ = ["run_odometry", "OdometrySummary", "LogResult"]


@dataclass(frozen=True)
class LogResult:
    """What was written for one log."""

    log_id: str
    n_keyframes: int
    vo_tracked_frac: float
    n_poses_frame: int
    n_poses_rate: int
    solver: str
    vo_s: float
    build_s: float
    solve_s: float
    marginals_s: float
    scale_source: str
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class OdometrySummary:
    lake: str
    logs: tuple[LogResult, ...] = field(default_factory=tuple)


def _ns_to_s(t: np.ndarray, t0: int) -> np.ndarray:
    return (np.asarray(t, dtype=np.int64) - t0).astype(float) * 1e-9


def _metadata(lake: Lake, log_id: str) -> dict[str, Any]:
    if not lake.has("logs", log_id):
        return {}
    df = lake.read("logs", log_id)
    if df.height == 0 or df["metadata_json"][0] is None:
        return {}
    out = json.loads(df["metadata_json"][0])
    return out if isinstance(out, dict) else {}


def _find_hard_iron(meta: dict[str, Any]) -> np.ndarray | None:
    for rec in meta.values():
        if not isinstance(rec, dict):
            continue
        for k, v in rec.items():
            if "hard_iron" in k:
                try:
                    val = json.loads(v) if isinstance(v, str) else v
                    arr = np.asarray(val, dtype=float).ravel()
                    if arr.shape == (3,):
                        return arr
                except (ValueError, TypeError):
                    continue
    return None


def _camera_k(lake: Lake, log_id: str) -> np.ndarray:
    cams = lake.read("cameras", log_id).filter(pl.col("camera") == "down")
    if cams.height == 0:
        raise OdometryError(f"log {log_id}: no 'down' calibration in table cameras")
    c = cams.row(0, named=True)
    return np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])


def _vo_from_table(df: pl.DataFrame) -> tuple[VOKeyframes, np.ndarray, np.ndarray]:
    """A stored ``vo`` partition back to keyframes (body-frame motion) and its scales."""
    q = df.select("dqw", "dqx", "dqy", "dqz").to_numpy()
    r_b = matrix_from_quat(q).reshape(-1, 3, 3)
    t_b = df.select("dx", "dy", "dz").to_numpy()
    kf = VOKeyframes(
        t_ns=df["t_ns"].to_numpy(),
        frame_idx=df["frame_idx"].fill_null(-1).to_numpy()
        if "frame_idx" in df.columns
        else np.full(df.height, -1),
        tracked=df["tracked"].to_numpy(),
        n_tracks=df["n_tracks"].fill_null(0).to_numpy().astype(np.int32),
        n_inliers=df["n_inliers"].fill_null(0).to_numpy().astype(np.int32),
        segment=df["segment_id"].fill_null(0).to_numpy().astype(np.int32),
        r_cam=np.einsum("ji,njk,kl->nil", R_BC_DOWN, r_b, R_BC_DOWN),
        t_cam=t_b @ R_BC_DOWN,
        points=[np.zeros((0, 3)) for _ in range(df.height)],
    )
    raw = (
        df["scale_raw"].fill_null(np.nan).to_numpy()
        if "scale_raw" in df.columns
        else np.full(df.height, np.nan)
    )
    return kf, df["scale_est"].fill_null(np.nan).to_numpy(), raw


def _process(lake: Lake, log_id: str, cfg: OdometryConfig) -> LogResult:
    warnings: list[str] = []
    imu = lake.read("imu", log_id)
    if imu.height < 2:
        raise OdometryError(f"log {log_id}: no IMU data (table imu is empty); cannot smooth")
    down = lake.scan("frames", log_id).filter(pl.col("camera") == "down")
    down_t = down.select("t_ns", "frame_idx").collect()
    if down_t.height < 2:
        raise OdometryError(
            f"log {log_id}: no downward camera frames (table frames, camera 'down')"
        )
    g = cfg.graph
    b_world = np.asarray(g.earth_field_t)
    t0 = int(imu["t_ns"][0])
    imu_t = _ns_to_s(imu["t_ns"].to_numpy(), t0)
    gyro = imu.select("gx", "gy", "gz").to_numpy()
    acc = imu.select("ax", "ay", "az").to_numpy()
    # --- VO --------------------------------------------------------------------------
    tv = time.perf_counter()
    stored = lake.read("vo", log_id) if lake.has("vo", log_id) else None
    if stored is not None and stored.height > 1 and not cfg.vo.force:
        kf, scale_s, scale_raw = _vo_from_table(stored)
        scale_source = "stored vo table"
        source = stored["source"][0] or "stored"
    else:
        k_mat = _camera_k(lake, log_id)

        def prior(a_ns: int, b_ns: int) -> np.ndarray:
            rb = gyro_rotation(imu_t, gyro, (a_ns - t0) * 1e-9, (b_ns - t0) * 1e-9)
            return R_BC_DOWN.T @ rb @ R_BC_DOWN

        vo = VisualOdometry(k_mat, cfg.vo, rotation_prior=prior)
        for batch in lake.iter_batches("frames", log_id, ["camera", "t_ns", "frame_idx", "image"]):
            for cam, t_ns, idx, img in zip(
                batch.column("camera").to_pylist(), batch.column("t_ns").to_pylist(),
                batch.column("frame_idx").to_pylist(), batch.column("image").to_pylist(),
                strict=True,
            ):  # fmt: skip
                if cam == "down":
                    vo.push(int(t_ns), int(idx), decode_gray(img))
        kf = vo.result()
        source = "computed"
        # --- sonar scale -----------------------------------------------------------------
        sonar = lake.read("sonar", log_id) if lake.has("sonar", log_id) else None
        kf_s = _ns_to_s(kf.t_ns, t0)
        scale_raw = np.full(len(kf), np.nan)
        if sonar is not None and sonar.filter(pl.col("valid")).height > 0:
            sv = sonar.filter(pl.col("valid") & pl.col("range_m").is_finite())
            st = _ns_to_s(sv["t_ns"].to_numpy(), t0)
            sr = sv["range_m"].to_numpy()
            for i in np.flatnonzero(kf.tracked):
                j = int(np.searchsorted(st, kf_s[i], side="right")) - 1  # latest reading
                if j >= 0 and kf_s[i] - st[j] <= 0.3:
                    scale_raw[i] = scale_estimate(kf.points[i], float(sr[j]), cfg.scale)
            scale_s = smooth_scales(scale_raw, kf.segment, cfg.scale.horizon)
            scale_source = "sonar"
        else:
            scale_s = np.full(len(kf), np.nan)
            scale_source = "speed prior"
            warnings.append(f"log {log_id}: no valid sonar; VO scale from the speed prior")
        # segments without any sonar estimate: units per metre from the speed prior
        for seg in np.unique(kf.segment[kf.tracked]):
            m = kf.segment == seg
            if not np.isfinite(scale_s[m]).any():
                dts = np.r_[np.nan, np.diff(kf_s)][m & kf.tracked]
                u = np.linalg.norm(kf.t_cam[m & kf.tracked], axis=1)
                scale_s[m] = float(np.nanmedian(u / (g.thrust_speed_mps * dts)))
    vo_s = time.perf_counter() - tv
    # --- graph inputs ------------------------------------------------------------------
    t = _ns_to_s(kf.t_ns, t0)
    keep = np.r_[True, np.diff(t) > 1e-6]
    if not keep.all():
        raise OdometryError(f"log {log_id}: duplicate VO keyframe times in table vo")
    dep = lake.read("depth", log_id) if lake.has("depth", log_id) else None
    depth_kf = (
        interp_rows(t, _ns_to_s(dep["t_ns"].to_numpy(), t0), dep["depth_m"].to_numpy())[:, 0]
        if dep is not None and dep.height
        else np.full(len(t), np.nan)
    )
    if dep is None or dep.height == 0:
        warnings.append(f"log {log_id}: no depth; z is unconstrained but for the IMU")
    mag = lake.read("mag", log_id) if lake.has("mag", log_id) else None
    if mag is not None and mag.height:
        m_all = mag.select("mx", "my", "mz").to_numpy()
        hard = (
            np.asarray(g.hard_iron_t)
            if g.hard_iron_t is not None
            else _find_hard_iron(_metadata(lake, log_id))
        )
        if hard is None:
            hard, cover = hard_iron_circle_fit(m_all, b_world)
            if cover < np.pi:
                warnings.append(
                    f"log {log_id}: heading spans {np.degrees(cover):.0f} deg; hard-iron fit weak"
                )
        mag_kf = interp_rows(t, _ns_to_s(mag["t_ns"].to_numpy(), t0), m_all - hard)
    else:
        mag_kf = np.full((len(t), 3), np.nan)
        warnings.append(f"log {log_id}: no magnetometer; heading from the gyro alone")
    acc_kf = interp_rows(t, imu_t, acc)
    ok_mag = np.all(np.isfinite(mag_kf), axis=1)
    mag_init = np.where(ok_mag[:, None], mag_kf, b_world @ np.eye(3))
    r0, p0, v0 = dead_reckoning(t, acc_kf, mag_init, depth_kf, b_world, g.thrust_speed_mps)
    tracked = kf.tracked & np.isfinite(scale_s) & (scale_s > 0) & cfg.use_vo
    s_safe = np.where(tracked, scale_s, 1.0)
    vo_r = np.einsum("ij,njk,lk->nil", R_BC_DOWN, kf.r_cam, R_BC_DOWN)
    vo_t = (kf.t_cam @ R_BC_DOWN.T) / s_safe[:, None]
    inp = GraphInputs(
        t, imu_t, gyro, acc, depth_kf, mag_kf, acc_kf, tracked, vo_r, vo_t, r0, p0, v0, b_world
    )
    try:
        sol = solve(inp, g, cfg.solver)
    except RuntimeError as e:
        raise OdometryError(
            f"log {log_id}: solver {cfg.solver} failed: {str(e).splitlines()[0]}"
        ) from None
    # --- outputs -------------------------------------------------------------------------
    front = lake.scan("frames", log_id).filter(pl.col("camera") == "front").select("t_ns").collect()
    t_front = front["t_ns"].to_numpy()
    step = int(round(1e9 / cfg.rate_hz))
    t_rate = np.arange(kf.t_ns[0], kf.t_ns[-1] + 1, step, dtype=np.int64)
    origin = sol.p[0, :2].copy()
    parts = []
    for kind, tq_ns in (("frame", t_front), ("rate", t_rate)):
        if len(tq_ns) == 0:
            continue
        parts.append(_poses_frame(log_id, kind, tq_ns, t0, sol, tracked, origin))
    poses = pl.concat(parts) if parts else None
    q_b = quat_from_matrix(vo_r)
    t_units_b = kf.t_cam @ R_BC_DOWN.T
    vo_df = pl.DataFrame({
        "log_id": log_id, "t_ns": kf.t_ns, "tracked": kf.tracked,
        "n_points": np.array([len(p) for p in kf.points], np.int32),
        "scale_est": scale_s, "dx": t_units_b[:, 0], "dy": t_units_b[:, 1], "dz": t_units_b[:, 2],
        "dqw": q_b[:, 0], "dqx": q_b[:, 1], "dqy": q_b[:, 2], "dqz": q_b[:, 3],
        "n_tracks": kf.n_tracks, "n_inliers": kf.n_inliers, "source": source,
        "scale_raw": scale_raw, "segment_id": kf.segment, "frame_idx": kf.frame_idx,
    })  # fmt: skip
    with lake.transaction() as tx:
        tx.write("vo", log_id, vo_df)
        if poses is not None:
            tx.write("poses", log_id, poses)
    return LogResult(
        log_id, len(kf), float(kf.tracked.mean()), len(t_front), len(t_rate), sol.solver,
        vo_s, sol.build_s, sol.solve_s, sol.marginals_s, scale_source, tuple(warnings),
    )  # fmt: skip


def _poses_frame(
    log_id: str, kind: str, tq_ns: np.ndarray, t0: int, sol: GraphSolution,
    tracked: np.ndarray, origin: np.ndarray,
) -> pl.DataFrame:  # fmt: skip
    p, v, q, s, k = interpolate_states(_ns_to_s(tq_ns, t0), sol.t, sol.p, sol.v, sol.r, sol.sigma_p)
    return pl.DataFrame({
        "log_id": log_id, "t_ns": tq_ns, "x": p[:, 0] - origin[0], "y": p[:, 1] - origin[1],
        "z": p[:, 2], "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
        "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
        "sigma_x": s[:, 0], "sigma_y": s[:, 1], "sigma_z": s[:, 2],
        "vo_ok": tracked[k], "solver": sol.solver, "pipeline_version": PIPELINE_VERSION,
        "kind": kind,
    })  # fmt: skip


def run_odometry(
    lake_root: str | Path,
    *,
    log_id: str | None = None,
    config: OdometryConfig = OdometryConfig(),  # noqa: B008
) -> OdometrySummary:
    """Smooth one log (or every log with IMU data) and write its ``vo`` and ``poses``.

    Raises :class:`OdometryError` naming the log and what is missing (IMU, down frames).
    """
    lake = Lake(lake_root)
    ids = [log_id] if log_id else sorted(set(lake.keys("imu")) | set(lake.keys("frames")))
    if not ids:
        raise OdometryError(f"lake {lake.root}: no logs with imu or frames")
    return OdometrySummary(str(lake.root), tuple(_process(lake, i, config) for i in ids))
