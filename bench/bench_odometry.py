"""Odometry benchmark on a REAL 10-minute simulator log (surge preset): VO frames/s on the log's
160x120 down frames (JPEG decode included; the opt-in bundle refinement beside it), graph build
and solve wall time per solver.

    .venv/bin/python bench/bench_odometry.py [--lake DIR] [--vo-frames N] [--isam2]

The lake must hold one ingested log (``nav2goal simulate-logs --minutes 10 --world surge`` then
``nav2goal ingest``). Without ``--lake`` it reuses $NAV2GOAL_BENCH_LAKE or /tmp/o2/lake10, else
simulates and ingests one once into /tmp/nav2goal_bench (several CPU minutes). VO is timed on the
first ``--vo-frames`` down frames (default 4500, 5 minutes of log) to keep the default run short;
the graph is built from the log's stored VO (computed once if absent). Full iSAM2 re-solves the
whole graph incrementally and is slow on long logs: ``--isam2`` adds it. Each solver's figure is
one pass; where the stage computes the sonar scale it solves twice (the second pass after
``scale.graph_referenced_scales``), so its own log line ("solve X s over N solves") is about
twice the figure here.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from pipelines.odometry.bundle import refine_keyframes  # noqa: E402
from pipelines.odometry.config import OdometryConfig  # noqa: E402
from pipelines.odometry.geometry import R_BC_DOWN  # noqa: E402
from pipelines.odometry.graph import resolve_speed_prior  # noqa: E402
from pipelines.odometry.prepare import gyro_rotation, interp_rows  # noqa: E402
from pipelines.odometry.run import (  # noqa: E402
    _camera_k,
    _ns_to_s,
    gyro_bias_presolve,
    prepare_log,
    run_odometry,
)
from pipelines.odometry.solvers import solve  # noqa: E402
from pipelines.odometry.vo import VisualOdometry, decode_gray  # noqa: E402
from storage import Lake  # noqa: E402


def _find_lake(arg: str | None) -> Path:
    for cand in (arg, os.environ.get("NAV2GOAL_BENCH_LAKE"), "/tmp/o2/lake10"):
        if cand and Lake(cand).keys("imu"):
            return Path(cand)
    root = Path("/tmp/nav2goal_bench")
    if not Lake(root / "lake").keys("imu"):
        print("no 10-minute log found: simulating one (surge, seed 1) into /tmp/nav2goal_bench")
        exe = Path(sys.executable).with_name("nav2goal")
        subprocess.run([str(exe), "simulate-logs", "--out", str(root / "logs"), "--seed", "1",
                        "--minutes", "10", "--world", "surge"], check=True)  # fmt: skip
        logs = sorted(str(p) for p in (root / "logs").glob("*.mcap"))
        subprocess.run([str(exe), "ingest", *logs, "--lake", str(root / "lake")], check=True)
    return root / "lake"


def interp_rot(tq: np.ndarray, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.asarray(Slerp(t, Rotation.from_matrix(r))(np.clip(tq, t[0], t[-1])).as_matrix())


def bench_vo(
    lake: Lake, log_id: str, n_frames: int, refine_px: float | None = None, bundle_window: int = 0
) -> tuple[float, int, float, float]:
    """(frames/s, frames, tracked fraction, bundle refinement s) of gyro-aided VO over the
    first n down frames, the opt-in bundle refinement (``bundle_window`` >= 3) included in the
    frames/s; ``refine_px``: the translation refinement's scale (None: the default, 0: off)."""
    imu = lake.read("imu", log_id)
    t0 = int(imu["t_ns"][0])
    imu_t = _ns_to_s(imu["t_ns"].to_numpy(), t0)
    gyro = imu.select("gx", "gy", "gz").to_numpy()
    frames = (
        lake.scan("frames", log_id)
        .filter(pl.col("camera") == "down")
        .select("t_ns", "frame_idx", "image")
        .head(n_frames)
        .collect()
    )

    def prior(a: int, b: int):  # type: ignore[no-untyped-def]
        rb = gyro_rotation(imu_t, gyro, (a - t0) * 1e-9, (b - t0) * 1e-9)
        return R_BC_DOWN.T @ rb @ R_BC_DOWN

    cfg = OdometryConfig().vo.model_copy(update={"bundle_window": bundle_window})
    if refine_px is not None:
        cfg = cfg.model_copy(update={"translation_refine_px": refine_px})
    vo = VisualOdometry(_camera_k(lake, log_id), cfg, rotation_prior=prior)
    rows = list(zip(frames["t_ns"], frames["frame_idx"], frames["image"], strict=True))
    t1 = time.perf_counter()
    for t, i, b in rows:
        vo.push(int(t), int(i), decode_gray(b))
    t2 = time.perf_counter()
    kf = refine_keyframes(vo.result(), _camera_k(lake, log_id), cfg.bundle_window,
                          cfg.bundle_cauchy_px)  # fmt: skip
    t3 = time.perf_counter()
    return len(rows) / (t3 - t1), len(rows), float(kf.tracked.mean()), t3 - t2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lake")
    ap.add_argument("--vo-frames", type=int, default=4500)
    ap.add_argument("--isam2", action="store_true")
    a = ap.parse_args()
    root = _find_lake(a.lake)
    lake = Lake(root)
    log_id = sorted(lake.keys("imu"))[0]
    minutes = (lake.read("imu", log_id)["t_ns"][-1] - lake.read("imu", log_id)["t_ns"][0]) / 6e10
    print(f"lake {root}, log {log_id}: {minutes:.1f} min")
    fps, n, tr, _ = bench_vo(lake, log_id, a.vo_frames)
    print(f"VO (KLT + essential matrix, gyro rotation), 160x120 JPEG, {n} frames: {fps:.0f} "
          f"frames/s, tracked {tr:.0%} of keyframes (target >= 50: {fps / 50:.1f}x)")  # fmt: skip
    fps_ba, _, _, ba_s = bench_vo(lake, log_id, a.vo_frames, bundle_window=5)
    print(f"  with the opt-in bundle refinement (bundle_window 5): {fps_ba:.0f} frames/s, "
          f"{fps / fps_ba:.2f}x slower (side by side), the refinement {ba_s:.1f} s")  # fmt: skip
    fps0, _, _, _ = bench_vo(lake, log_id, a.vo_frames, refine_px=0.0)
    print(f"  the translation refinement's cost: {fps0:.0f} frames/s without it, "
          f"{fps / fps0:.2f}x with it (side by side)")  # fmt: skip
    if not lake.has("vo", log_id):
        print("no stored vo table: running the stage once to compute it")
        run_odometry(root, log_id=log_id)
    t1 = time.perf_counter()
    prep = prepare_log(lake, log_id, OdometryConfig())
    print(f"read sensors + stored VO + graph inputs: {time.perf_counter() - t1:.1f} s, "
          f"{prep.inputs.n} keyframes, VO links {int(prep.inputs.vo_ok.sum())}")  # fmt: skip
    inp = prep.inputs
    grid = np.arange(0.0, inp.imu_t[-1], OdometryConfig().vo.presolve_step_s)
    pre = replace(
        inp, t=grid, depth=np.interp(grid, inp.t, inp.depth),
        mag=interp_rows(grid, inp.t, inp.mag, 5.0), accel_kf=interp_rows(grid, inp.imu_t, inp.accel),
        vo_ok=np.zeros(len(grid), bool), vo_r=np.broadcast_to(np.eye(3), (len(grid), 3, 3)),
        vo_t=np.zeros((len(grid), 3)), init_r=interp_rot(grid, inp.t, inp.init_r),
        init_p=interp_rows(grid, inp.t, inp.init_p, 5.0), init_v=interp_rows(grid, inp.t, inp.init_v, 5.0),
    )  # fmt: skip
    t3 = time.perf_counter()
    gyro_bias_presolve(pre, OdometryConfig())
    print(f"gyro-bias presolve (VO-free batch, {len(grid)} states at 1 s): "
          f"{time.perf_counter() - t3:.1f} s")  # fmt: skip
    # the speed prior as the stage resolves it (the surge model where the log has one)
    graph_cfg, surge = resolve_speed_prior(inp, OdometryConfig().graph)
    period = "none" if surge is None else f"{surge.period_s:.2f} s"
    print(f"speed prior: sigma {graph_cfg.water_speed_sigma_mps:.2f} m/s, surge {period}")
    solvers = ["batch", "fixed-lag"] + (["isam2"] if a.isam2 else [])
    base = None
    for name in solvers:
        t2 = time.perf_counter()
        sol = solve(prep.inputs, graph_cfg, name)  # type: ignore[arg-type]
        wall = time.perf_counter() - t2
        base = base or sol.solve_s
        print(f"{name:9s} build {sol.build_s:.2f} s, solve {sol.solve_s:.2f} s "
              f"({sol.solve_s / base:.1f}x batch), marginals {sol.marginals_s:.2f} s, total "
              f"{wall:.2f} s over {sol.n_solves} solves (hard-iron refinement: "
              f"{np.linalg.norm(sol.hard_iron_correction_t) * 1e9:.0f} nT); "
              f"batch solve target <= 60 s: {60 / base:.0f}x margin")  # fmt: skip
    if surge is not None and base:
        plain, _ = resolve_speed_prior(inp, OdometryConfig().graph.model_copy(
            update={"surge_model": False}))  # fmt: skip
        sol = solve(prep.inputs, plain, "batch")
        print(f"batch without the surge model: solve {sol.solve_s:.2f} s; the model costs "
              f"{base / sol.solve_s:.2f}x (side by side)")  # fmt: skip


if __name__ == "__main__":
    main()
