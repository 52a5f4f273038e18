"""The odometry stage's one I/O module: read a log's tables, run VO, scale and the graph,
write ``vo`` and ``poses``. Everything else in the package is pure."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from evo.core.trajectory import PoseTrajectory3D

from pipelines.odometry.bundle import refine_keyframes
from pipelines.odometry.config import GraphConfig, OdometryConfig
from pipelines.odometry.depth_check import check_directions, depth_noise, untrack
from pipelines.odometry.errors import OdometryError
from pipelines.odometry.evaluation import (
    ScaleAccuracy,
    TrajectoryMetrics,
    evaluate,
    poses_scale,
    scale_accuracy,
    trajectory,
    vo_only_track,
)
from pipelines.odometry.geometry import R_BC_DOWN, matrix_from_quat, quat_from_matrix
from pipelines.odometry.graph import GraphInputs, resolve_speed_prior
from pipelines.odometry.plots import plot_trajectories
from pipelines.odometry.prepare import (
    dead_reckoning,
    gyro_rotation,
    hard_iron_circle_fit,
    interp_rows,
    interpolate_states,
)
from pipelines.odometry.scale import graph_referenced_scales, sonar_at, vo_scales
from pipelines.odometry.solvers import GraphSolution, solve, solve_batch
from pipelines.odometry.surge import SurgeFit
from pipelines.odometry.vo import VisualOdometry, VOKeyframes, decode_gray
from pipelines.version import PIPELINE_VERSION
from storage import Lake

__all__ = [
    "run_odometry",
    "prepare_log",
    "compute_vo",
    "OdometrySummary",
    "LogResult",
    "PreparedLog",
]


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
    #: the speed prior's sigma the graph used (m/s; graph.water_speed_sigma)
    water_speed_sigma_mps: float = float("nan")
    #: the hard-iron correction the solve refined (tesla, body; heading.refine_hard_iron)
    hard_iron_correction_t: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: graph solves run (1 + hard-iron refinement passes)
    n_solves: int = 1
    #: the surge the graph modelled under the speed prior (graph.detect_surge): period (s)
    #: and largest speed (m/s) where VO tracks, NaN where none was found
    surge_period_s: float = float("nan")
    surge_amplitude_mps: float = float("nan")


@dataclass(frozen=True)
class OdometrySummary:
    lake: str
    logs: tuple[LogResult, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class PreparedLog:
    """One log ready for the graph: VO keyframes, scales and the graph inputs (times in s from
    ``t0`` ns, the first IMU stamp)."""

    log_id: str
    t0: int
    kf: VOKeyframes
    scale_est: np.ndarray
    scale_raw: np.ndarray
    scale_source: str
    vo_source: str
    inputs: GraphInputs
    vo_s: float
    warnings: tuple[str, ...] = ()
    #: the depth sensor's white noise (m), measured from its samples (NaN without depth)
    depth_noise_m: float = float("nan")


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


#: metadata keys that hold a magnetometer hard-iron CALIBRATION (what a calibration routine
#: measured), never the simulator's true offset (``hard_iron_t`` is hidden state)
HARD_IRON_CALIBRATION_KEYS = ("hard_iron_estimate_t", "hard_iron_calibration_t")


def _find_hard_iron(meta: dict[str, Any]) -> np.ndarray | None:
    """A hard-iron calibration (tesla, body) from the log metadata, searching one level of JSON
    values too (the simulator writes it inside ``nav2goal.robot.biases_json``)."""

    def look(d: dict[str, Any], depth: int) -> np.ndarray | None:
        for k, v in d.items():
            val = v
            if isinstance(v, str) and v[:1] in "[{":
                try:
                    val = json.loads(v)
                except ValueError:
                    continue
            if k in HARD_IRON_CALIBRATION_KEYS:
                try:
                    arr = np.asarray(val, dtype=float).ravel()
                except (ValueError, TypeError):
                    continue
                if arr.shape == (3,) and np.all(np.isfinite(arr)):
                    return arr
            elif isinstance(val, dict) and depth < 2:
                found = look(val, depth + 1)
                if found is not None:
                    return found
        return None

    return look(meta, 0)


def _camera_k(lake: Lake, log_id: str) -> np.ndarray:
    cams = lake.read("cameras", log_id).filter(pl.col("camera") == "down")
    if cams.height == 0:
        raise OdometryError(f"log {log_id}: no 'down' calibration in table cameras")
    c = cams.row(0, named=True)
    return np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])


def _vo_from_table(df: pl.DataFrame) -> tuple[VOKeyframes, np.ndarray, np.ndarray]:
    """A stored ``vo`` partition back to keyframes (body-frame motion) and its scales."""
    # untracked rows hold no motion (nulls): the identity here, as the VO's own untracked rows
    q = df.select(pl.col("dqw").fill_null(1.0), pl.col("dqx", "dqy", "dqz").fill_null(0.0))
    r_b = matrix_from_quat(q.to_numpy()).reshape(-1, 3, 3)
    t_b = df.select("dx", "dy", "dz").fill_null(0.0).to_numpy()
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
        point_ids=[np.zeros(0, np.int64) for _ in range(df.height)],
    )
    raw = (
        df["scale_raw"].fill_null(np.nan).to_numpy()
        if "scale_raw" in df.columns
        else np.full(df.height, np.nan)
    )
    return kf, df["scale_est"].fill_null(np.nan).to_numpy(), raw


def command_changes(lake: Lake, log_id: str, t0: int) -> np.ndarray | None:
    """Times (s since ``t0``) of the logged commands that changed the yaw or pitch class, where
    the body rate may jump; None without an ``actions`` table."""
    if not lake.has("actions", log_id):
        return None
    a = lake.read("actions", log_id).sort("t_ns")
    yaw, pitch = a["yaw_class"].to_numpy(), a["pitch_class"].to_numpy()
    changed = np.r_[False, (np.diff(yaw) != 0) | (np.diff(pitch) != 0)]
    return np.asarray(_ns_to_s(a["t_ns"].to_numpy()[changed], t0), dtype=float)


def compute_vo(
    lake: Lake, log_id: str, cfg: OdometryConfig, imu_t: np.ndarray, gyro: np.ndarray, t0: int
) -> VOKeyframes:
    """Run the gyro-aided VO over a log's down frames (streamed from the lake)."""
    k_mat = _camera_k(lake, log_id)
    r_bc = _down_r_bc(_metadata(lake, log_id), log_id)
    jumps = command_changes(lake, log_id, t0) if cfg.vo.rate_jumps_at_commands else None

    def prior(a_ns: int, b_ns: int) -> np.ndarray:
        rb = gyro_rotation(imu_t, gyro, (a_ns - t0) * 1e-9, (b_ns - t0) * 1e-9, jumps)
        return np.asarray(r_bc.T @ rb @ r_bc, dtype=float)

    vo = VisualOdometry(k_mat, cfg.vo, rotation_prior=prior)
    for batch in lake.iter_batches("frames", log_id, ["camera", "t_ns", "frame_idx", "image"]):
        for cam, t_ns, idx, img in zip(
            batch.column("camera").to_pylist(), batch.column("t_ns").to_pylist(),
            batch.column("frame_idx").to_pylist(), batch.column("image").to_pylist(),
            strict=True,
        ):  # fmt: skip
            if cam == "down":
                vo.push(int(t_ns), int(idx), decode_gray(img))
    return refine_keyframes(vo.result(), k_mat, cfg.vo.bundle_window, cfg.vo.bundle_cauchy_px,
                            min_shared=cfg.scale.min_shared_tracks)  # fmt: skip


def _down_r_bc(meta: dict[str, Any], log_id: str) -> np.ndarray:
    """The down camera's R_bc from the log metadata (``nav2goal.sensors.down_json``) if stated,
    else docs/conventions.md's; refuses one that is not the convention's (the graph assumes it)."""
    rec = meta.get("nav2goal.sensors", {})
    raw = rec.get("down_json") if isinstance(rec, dict) else None
    if raw is None:
        return R_BC_DOWN
    try:
        r = np.asarray(json.loads(raw)["R_bc"], dtype=float)
    except (ValueError, KeyError, TypeError):
        raise OdometryError(
            f"log {log_id}: metadata nav2goal.sensors.down_json has no R_bc"
        ) from None
    if r.shape != (3, 3) or not np.allclose(r, R_BC_DOWN, atol=1e-6):
        raise OdometryError(
            f"log {log_id}: down camera R_bc {r.tolist()} differs from docs/conventions.md's"
        )
    return r


def _sensor_inputs(
    t: np.ndarray,
    imu_t: np.ndarray, gyro: np.ndarray, acc: np.ndarray,
    dep: tuple[np.ndarray, np.ndarray] | None,
    mag: tuple[np.ndarray, np.ndarray] | None,
    b_world: np.ndarray, thrust: float,
    vo: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> GraphInputs:  # fmt: skip
    """Graph inputs at times ``t`` (s): depth, corrected field, accelerometer, dead reckoning;
    ``vo`` = (tracked, body rotations, metric translations) or none (no VO links)."""
    n = len(t)
    depth_kf = interp_rows(t, dep[0], dep[1])[:, 0] if dep is not None else np.full(n, np.nan)
    mag_kf = interp_rows(t, mag[0], mag[1]) if mag is not None else np.full((n, 3), np.nan)
    acc_kf = interp_rows(t, imu_t, acc)
    ok_mag = np.all(np.isfinite(mag_kf), axis=1)
    mag_init = np.where(ok_mag[:, None], mag_kf, b_world @ np.eye(3))
    r0, p0, v0 = dead_reckoning(t, acc_kf, mag_init, depth_kf, b_world, thrust)
    if vo is None:
        vo = (np.zeros(n, bool), np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3)))
    return GraphInputs(
        t, imu_t, gyro, acc, depth_kf, mag_kf, acc_kf, vo[0], vo[1], vo[2], r0, p0, v0, b_world
    )


def gyro_bias_presolve(inp: GraphInputs, cfg: OdometryConfig) -> tuple[np.ndarray, np.ndarray]:
    """Gyro bias (rad/s, body) over time from a VO-free batch solve (IMU, magnetometer, depth,
    speed prior) on ``inp``'s grid: returns (t, bias (n, 3)). The VO's rotation prior integrates
    the gyro over a keyframe pair; an uncorrected bias of 0.01 rad/s over 0.3 s shifts the
    flow by about 0.3 px against 8 px of parallax, biasing the triangulated depths (and so the
    sonar scale) by about 4 %: measured on a simulator log with a 0.012 rad/s pitch-rate bias."""
    sol = solve_batch(inp, cfg.graph, use_vo=False, marginals=False)
    return inp.t, sol.bias[:, 3:6]


def prepare_log(lake: Lake, log_id: str, cfg: OdometryConfig) -> PreparedLog:
    """Read a log's sensors, run (or reuse) VO and the sonar scale, build the graph inputs.

    Raises :class:`OdometryError` naming the log and what is missing (IMU, down frames).
    """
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
    dep_df = lake.read("depth", log_id) if lake.has("depth", log_id) else None
    dep = None
    if dep_df is not None and dep_df.height:
        dep = (_ns_to_s(dep_df["t_ns"].to_numpy(), t0), dep_df["depth_m"].to_numpy())
    else:
        warnings.append(f"log {log_id}: no depth; z is unconstrained but for the IMU")
    mag_df = lake.read("mag", log_id) if lake.has("mag", log_id) else None
    mag = None
    if mag_df is not None and mag_df.height:
        m_all = mag_df.select("mx", "my", "mz").to_numpy()
        hard = (
            np.asarray(g.hard_iron_t)
            if g.hard_iron_t is not None
            else _find_hard_iron(_metadata(lake, log_id))
        )
        if hard is None:
            hard, cover = hard_iron_circle_fit(m_all, b_world)
            if cover < np.pi:
                hard = np.zeros(3)
                warnings.append(
                    f"log {log_id}: no hard-iron calibration in the log metadata and the heading "
                    f"spans only {np.degrees(cover):.0f} deg (< 180) for a fit; magnetometer "
                    "used uncalibrated"
                )
        mag = (_ns_to_s(mag_df["t_ns"].to_numpy(), t0), m_all - hard)
    else:
        warnings.append(f"log {log_id}: no magnetometer; heading from the gyro alone")

    def inputs_at(t: np.ndarray, vo: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                  ) -> GraphInputs:  # fmt: skip
        return _sensor_inputs(t, imu_t, gyro, acc, dep, mag, b_world, g.thrust_speed_mps, vo)

    # --- VO ----------------------------------------------------------------------------
    tv = time.perf_counter()
    stored = lake.read("vo", log_id) if lake.has("vo", log_id) else None
    if stored is not None and stored.height > 1 and not cfg.vo.force:
        kf, scale_s, scale_raw = _vo_from_table(stored)
        scale_source = "stored vo table"
        source = stored["source"][0] or "stored"
    else:
        gyro_vo = gyro
        if cfg.vo.gyro_bias_presolve:
            grid = np.arange(0.0, imu_t[-1], cfg.vo.presolve_step_s)
            try:
                bt, bias = gyro_bias_presolve(inputs_at(grid), cfg)
                gyro_vo = gyro - interp_rows(imu_t, bt, bias, max_gap_s=np.inf)
            except RuntimeError as e:
                warnings.append(f"log {log_id}: gyro-bias presolve failed ({str(e).strip()[:60]})")
        kf = compute_vo(lake, log_id, cfg, imu_t, gyro_vo, t0)
        source = "computed"
        # --- sonar scale, per keyframe -----------------------------------------------------
        kf_s = _ns_to_s(kf.t_ns, t0)
        sonar = lake.read("sonar", log_id) if lake.has("sonar", log_id) else None
        if sonar is not None and sonar.filter(pl.col("valid")).height > 0:
            sv = sonar.filter(pl.col("valid") & pl.col("range_m").is_finite())
            r_kf = sonar_at(kf_s, _ns_to_s(sv["t_ns"].to_numpy(), t0), sv["range_m"].to_numpy(),
                            cfg.scale.max_sonar_gap_s)  # fmt: skip
            scale_raw, scale_s = vo_scales(kf, r_kf, cfg.scale)
            scale_source = "sonar"
            n_tr = int(kf.tracked.sum())
            n_none = int((kf.tracked & ~np.isfinite(scale_s)).sum())
            if n_none:
                warnings.append(
                    f"log {log_id}: {n_none} of {n_tr} tracked VO pairs have no sonar scale "
                    "(no valid range, too few cone points or too little agreement in the "
                    f"smoothing window of {cfg.scale.horizon}); the graph bridges them with the "
                    "speed prior"
                )
        else:
            scale_raw = np.full(len(kf), np.nan)
            scale_s = scale_raw.copy()
            scale_source = "speed prior"
            warnings.append(f"log {log_id}: no valid sonar; VO scale from the speed prior")
        if scale_source == "speed prior":
            # units (one baseline) per metre if the robot moved at the thrust speed
            dts = np.r_[np.nan, np.diff(kf_s)]
            scale_s[kf.tracked] = 1.0 / (g.thrust_speed_mps * dts[kf.tracked])
    vo_s = time.perf_counter() - tv
    # --- graph inputs ------------------------------------------------------------------
    t = _ns_to_s(kf.t_ns, t0)
    if not np.all(np.diff(t) > 1e-6):
        raise OdometryError(f"log {log_id}: duplicate VO keyframe times in table vo")
    inp = inputs_at(t, _vo_measurements(kf, scale_s, cfg.use_vo))
    return PreparedLog(
        log_id, t0, kf, scale_s, scale_raw, scale_source, source, inp, vo_s, tuple(warnings),
        depth_noise(dep[1]) if dep is not None else float("nan"),
    )  # fmt: skip


def _vo_measurements(
    kf: VOKeyframes, scale_s: np.ndarray, use_vo: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The graph's VO measurements (body frame): which pairs link their keyframes, their
    rotations, and their translations in metres (units / scale)."""
    tracked = kf.tracked & np.isfinite(scale_s) & (scale_s > 0) & use_vo
    s_safe = np.where(tracked, scale_s, 1.0)
    vo_r = np.einsum("ij,njk,lk->nil", R_BC_DOWN, kf.r_cam, R_BC_DOWN)
    vo_t = (kf.t_cam @ R_BC_DOWN.T) / s_safe[:, None]
    return tracked, vo_r, vo_t


def _solve(
    log_id: str, inp: GraphInputs, cfg: OdometryConfig, metric_vo: bool, marginals: bool = True
) -> tuple[GraphSolution, GraphConfig, SurgeFit | None]:
    g, surge = resolve_speed_prior(inp, cfg.graph, metric_vo=metric_vo)
    try:
        return solve(inp, g, cfg.solver, marginals=marginals), g, surge
    except RuntimeError as e:  # gtsam's messages start with an empty line
        why = next((ln.strip() for ln in str(e).splitlines() if ln.strip()), type(e).__name__)
        raise OdometryError(f"log {log_id}: solver {cfg.solver} failed: {why}") from None


def _process(lake: Lake, log_id: str, cfg: OdometryConfig) -> LogResult:
    prep = prepare_log(lake, log_id, cfg)
    inp, kf, t0 = prep.inputs, prep.kf, prep.t0
    scale_s, scale_raw, source = prep.scale_est, prep.scale_raw, prep.vo_source
    warnings = list(prep.warnings)
    second = cfg.scale.graph_reference and prep.scale_source == "sonar"
    metric = prep.scale_source != "speed prior"
    # the first pass's sigmas are not kept where a second pass follows
    sol, g, surge = _solve(log_id, inp, cfg, metric_vo=metric, marginals=not second)
    n_solves, timing = sol.n_solves, np.array([sol.build_s, sol.solve_s, sol.marginals_s])
    if second:
        # pairs whose direction the depth sensor contradicts are untracked; then the sonar
        # scale again, judged by the graph's fused scale; then the graph again
        n_tracked = int(kf.tracked.sum())
        bad, tol, systematic = check_directions(kf, sol.r, sol.p, inp.depth,
                                                prep.depth_noise_m, cfg.scale)  # fmt: skip
        if systematic:
            warnings.append(
                f"log {log_id}: {int(bad.sum())} of {n_tracked} tracked VO pairs disagree with "
                f"the depth sensor's vertical motion by more than {1e3 * tol:.0f} mm, more than "
                f"{100 * cfg.scale.depth_check_max_frac:.0f} %: a systematic disagreement (the "
                "down camera's mounting, a lagging depth sensor?); none untracked"
            )
        elif bad.any():
            warnings.append(
                f"log {log_id}: {int(bad.sum())} of {n_tracked} tracked VO pairs untracked: "
                f"their direction's vertical motion is more than {1e3 * tol:.0f} mm from the "
                "depth sensor's"
            )
            kf = untrack(kf, bad)
            scale_raw = np.where(bad, np.nan, scale_raw)
        implied = poses_scale(sol.t, kf.t_cam, sol.t, sol.p)
        scale_s = graph_referenced_scales(kf, scale_raw, scale_s, implied, cfg.scale)
        vo_ok, vo_r, vo_t = _vo_measurements(kf, scale_s, cfg.use_vo)
        inp = replace(inp, vo_ok=vo_ok, vo_r=vo_r, vo_t=vo_t)
        sol, g, surge = _solve(log_id, inp, cfg, metric_vo=True)
        n_solves += sol.n_solves
        timing += [sol.build_s, sol.solve_s, sol.marginals_s]
    tracked, vo_r = inp.vo_ok, inp.vo_r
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
    }).with_columns(  # no motion invented where VO did not track (docs/lake.md)
        pl.when(pl.col("tracked")).then(pl.col(c)).otherwise(None).alias(c) for c in _MOTION
    )  # fmt: skip
    with lake.transaction() as tx:
        if prep.scale_source != "stored vo table":
            tx.write("vo", log_id, vo_df)
        if poses is not None:
            tx.write("poses", log_id, poses)
    return LogResult(
        log_id, len(kf), float(kf.tracked.mean()), len(t_front), len(t_rate), sol.solver,
        prep.vo_s, float(timing[0]), float(timing[1]), float(timing[2]), prep.scale_source,
        tuple(warnings), g.water_speed_sigma_mps,
        _xyz(sol.hard_iron_correction_t), n_solves,
        g.surge_period_s or float("nan"),
        float("nan") if surge is None else surge.amplitude_mps,
    )  # fmt: skip


_MOTION = ("dx", "dy", "dz", "dqw", "dqx", "dqy", "dqz")


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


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


@dataclass(frozen=True)
class LogEval:
    """Evaluation of one log: metrics per trajectory and the plot written."""

    log_id: str
    metrics: tuple[TrajectoryMetrics, ...]
    plot: str
    scale: ScaleAccuracy
    alignment: str = "origin (horizontal shift to the ground truth's start; no rotation/scale)"
    #: the smoothed poses' own scale: each tracked pair's VO units over the poses' displacement
    #: between its keyframes (:func:`evaluation.poses_scale`); None without poses
    poses_scale: ScaleAccuracy | None = None


@dataclass(frozen=True)
class EvalSummary:
    lake: str
    logs: tuple[LogEval, ...] = field(default_factory=tuple)
    skipped: tuple[str, ...] = ()


def _pose_traj(df: pl.DataFrame, t0: int, name: str) -> PoseTrajectory3D:
    return trajectory(
        _ns_to_s(df["t_ns"].to_numpy(), t0),
        df.select("x", "y", "z").to_numpy(),
        df.select("qw", "qx", "qy", "qz").to_numpy(),
        name,
    )


def _eval_log(lake: Lake, log_id: str, out: Path, cfg: OdometryConfig) -> LogEval:
    prep = prepare_log(lake, log_id, cfg)
    t0, inp = prep.t0, prep.inputs
    gt_df = lake.read("ground_truth", log_id)
    gt = _pose_traj(gt_df, t0, "ground_truth")
    scale = scale_accuracy(
        _ns_to_s(prep.kf.t_ns, t0), prep.kf.tracked, prep.scale_est,
        _ns_to_s(gt_df["t_ns"].to_numpy(), t0), gt_df.select("x", "y", "z").to_numpy(),
        source=prep.scale_source,
    )  # fmt: skip
    trajs: dict[str, PoseTrajectory3D] = {}
    p_scale = None
    if lake.has("poses", log_id):
        poses = lake.read("poses", log_id).filter(pl.col("kind") == "rate")
        if poses.height > 1:
            trajs["poses"] = _pose_traj(poses, t0, "poses")
            kf_s = _ns_to_s(prep.kf.t_ns, t0)
            implied = poses_scale(
                kf_s, prep.kf.t_cam, _ns_to_s(poses["t_ns"].to_numpy(), t0),
                poses.select("x", "y", "z").to_numpy(),
            )  # fmt: skip
            p_scale = scale_accuracy(
                kf_s, prep.kf.tracked, implied, _ns_to_s(gt_df["t_ns"].to_numpy(), t0),
                gt_df.select("x", "y", "z").to_numpy(), source="poses",
            )  # fmt: skip
    if lake.has("onboard_odom", log_id):
        trajs["onboard_odom"] = _pose_traj(lake.read("onboard_odom", log_id), t0, "onboard_odom")
    p_vo, q_vo = vo_only_track(
        inp.t, inp.vo_ok, inp.vo_r, inp.vo_t, inp.init_r[0], inp.imu_t, inp.gyro
    )
    p_vo[:, 2] += inp.init_p[0, 2]
    trajs["vo_only"] = trajectory(inp.t, p_vo, q_vo, "vo_only")
    trajs["dead_reckoning"] = trajectory(
        inp.t, inp.init_p, quat_from_matrix(inp.init_r), "dead_reckoning"
    )
    results, aligned = [], {}
    for name, tr in trajs.items():
        m, est_a, ref_a = evaluate(tr, gt, name)
        results.append(m)
        aligned[name] = (est_a, ref_a)
    out.mkdir(parents=True, exist_ok=True)
    plot = out / f"odometry_{log_id}.png"
    plot_trajectories(aligned, gt, plot, title=f"log {log_id}")
    ev = LogEval(log_id, tuple(results), str(plot), scale, poses_scale=p_scale)
    lake.write_meta(
        f"odometry_eval/{log_id}",
        {
            "log_id": log_id,
            "alignment": ev.alignment,
            "vo_tracked_frac": float(prep.kf.tracked.mean()),
            "scale_source": prep.scale_source,
            "plot": str(plot),
            "pipeline_version": PIPELINE_VERSION,
            "metrics": {m.name: m.as_dict() for m in results},
            "scale_accuracy": scale.as_dict(),
            "scale_accuracy_poses": None if p_scale is None else p_scale.as_dict(),
        },
    )
    return ev


def run_odometry_eval(
    lake_root: str | Path,
    out_dir: str | Path,
    *,
    log_id: str | None = None,
    config: OdometryConfig = OdometryConfig(),  # noqa: B008
) -> EvalSummary:
    """Compare ``poses``, ``onboard_odom``, VO-only and dead reckoning with ``ground_truth``
    (evo APE/RPE) for every log that has ground truth; a table per log in lake meta
    ``odometry_eval/<log_id>`` and a trajectory plot ``<out_dir>/odometry_<log_id>.png``."""
    lake = Lake(lake_root)
    ids = [log_id] if log_id else sorted(lake.keys("ground_truth"))
    if not ids:
        raise OdometryError(f"lake {lake.root}: no log has a ground_truth table to evaluate")
    done, skipped = [], []
    for i in ids:
        if not lake.has("ground_truth", i):
            raise OdometryError(f"log {i}: no ground_truth table; nothing to evaluate against")
        if not lake.has("vo", i):
            skipped.append(f"{i}: no vo table (run `nav2goal odometry` first)")
            continue
        done.append(_eval_log(lake, i, Path(out_dir), config))
    return EvalSummary(str(lake.root), tuple(done), tuple(skipped))
