"""Odometry benchmark on SYNTHETIC data of a 10-minute log's size (the simulator's logs were
not available when written): VO frames/s on rendered 160x120 down frames, and graph build /
solve / marginals wall time per solver for 600 s at 5 keyframes/s. `--isam2` adds full iSAM2.
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipelines.odometry.config import GraphConfig  # noqa: E402
from pipelines.odometry.geometry import triad  # noqa: E402
from pipelines.odometry.graph import GraphInputs  # noqa: E402
from pipelines.odometry.solvers import solve  # noqa: E402
from pipelines.odometry.synthetic import B_WORLD, Terrain, render_down, simulate_swim  # noqa: E402
from pipelines.odometry.vo import VisualOdometry, decode_gray  # noqa: E402


def bench_vo(n_frames: int = 225) -> float:
    s = simulate_swim(n_frames / 15 + 1, seed=1, current_amp=0.0)
    ter = Terrain(seed=1, size_m=30, res_m=0.015)
    arr = ter.arrays()
    k = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1]])
    jpgs = []
    for i in range(0, n_frames * 100 // 15, 100 // 15)[:n_frames]:
        p = s.p[i] - np.r_[s.p[0, :2], 0.0]
        img = render_down(arr, ter, p, s.r_wb[i], k, seafloor_z=s.p[0, 2] - 1.8)
        jpgs.append((int(s.t[i] * 1e9), i, cv2.imencode(".jpg", img)[1].tobytes()))
    vo = VisualOdometry(k)
    t0 = time.perf_counter()
    for t, i, b in jpgs:
        vo.push(t, i, decode_gray(b))
    return len(jpgs) / (time.perf_counter() - t0)


def graph_inputs(seconds: float) -> GraphInputs:
    s = simulate_swim(seconds, seed=3)
    idx = np.arange(0, len(s.t), 20)
    n = len(idx)
    vo_r, vo_t = np.zeros((n, 3, 3)), np.zeros((n, 3))
    for k in range(1, n):
        a, b = idx[k - 1], idx[k]
        vo_r[k], vo_t[k] = s.r_wb[a].T @ s.r_wb[b], s.r_wb[a].T @ (s.p[b] - s.p[a])
    ok = (s.t[idx] % 60) < 45
    mag = s.mag[idx] - s.hard_iron
    r0 = triad(s.accel[idx], mag, B_WORLD)
    p0 = np.zeros((n, 3))
    p0[:, 2] = -s.depth[idx]
    return GraphInputs(s.t[idx], s.t, s.gyro, s.accel, s.depth[idx], mag, s.accel[idx], ok,
                       vo_r, vo_t, r0, p0, r0 @ np.array([0.41, 0, 0]))  # fmt: skip


def main() -> None:
    fps = bench_vo()
    print(f"VO (calcOpticalFlowPyrLK + essential matrix), 160x120: {fps:.0f} frames/s "
          f"(target >= 50: {fps / 50:.1f}x)")  # fmt: skip
    inp = graph_inputs(600.0)
    solvers = ["batch", "fixed-lag"] + (["isam2"] if "--isam2" in sys.argv else [])
    base = None
    for name in solvers:
        t0 = time.perf_counter()
        sol = solve(inp, GraphConfig(), name)  # type: ignore[arg-type]
        wall = time.perf_counter() - t0
        base = base or wall
        print(f"{name:9s} {inp.n} keyframes: build {sol.build_s:.2f} s, solve {sol.solve_s:.2f} s,"
              f" marginals {sol.marginals_s:.2f} s, total {wall:.2f} s ({wall / base:.1f}x batch;"
              f" batch target <= 60 s)")  # fmt: skip


if __name__ == "__main__":
    main()
