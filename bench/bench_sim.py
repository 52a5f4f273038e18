"""Simulation speed: simulated seconds per wall second on one core, every sensor on, default
resolutions (160x120 cameras), writing a real MCAP log. Also the cost of each part, measured in
the same run, and the same run without cameras.

    .venv/bin/python bench/bench_sim.py [--seconds 30] [--preset surge]

CPU time (process_time) is printed beside wall time: on a shared machine it is the steadier one.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipelines.sim import CameraConfig, PinholeCamera, SimConfig, World, render, rotation, swim  # noqa: E402
from pipelines.sim.sensors import SensorSuite  # noqa: E402


def _timed(fn, n: int) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return (time.perf_counter() - w0) / n, (time.process_time() - c0) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--preset", default="surge")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    w0 = time.perf_counter()
    world = World.from_preset(args.preset, 1)
    build = time.perf_counter() - w0
    cfg = SimConfig()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        w0, c0 = time.perf_counter(), time.process_time()
        run = swim(world, seed=1, seconds=args.seconds, out=out, config=cfg)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        size = out.stat().st_size
    w0, c0 = time.perf_counter(), time.process_time()
    swim(
        world, seed=1, seconds=args.seconds, config=SimConfig(render_front=False, render_down=False)
    )
    wall_blind, cpu_blind = time.perf_counter() - w0, time.process_time() - c0
    # parts, at poses of the run
    poses = run.trajectory[:: max(1, len(run.trajectory) // 20)]
    it = iter(np.resize(np.arange(len(poses)), 10_000))
    front = PinholeCamera.make("front", CameraConfig())
    down = PinholeCamera.make("down", CameraConfig())
    R = rotation(0.5, 0.0)
    fw, fc = _timed(lambda: render(world, front, poses[next(it)], R), 20)
    dw, dc = _timed(lambda: render(world, down, poses[next(it)], R), 20)
    suite = SensorSuite(world, cfg, np.random.default_rng(0))
    from pipelines.sim.robot import RobotState

    st = RobotState(0.0, poses[0], 0.5, 0.0, 0.0, 0.0)
    sw, sc = _timed(lambda: suite.sonar(st), 50)
    print(f"world build ({args.preset}, {world.n}x{world.n} cells): {build:.2f} s")
    print(f"full run: {args.seconds:.0f} sim s, {run.n_messages} messages, {size / 1e6:.1f} MB")
    print(f"  wall {wall:.1f} s -> {args.seconds / wall:.2f} sim s per wall s (target >= 3)")
    print(f"  cpu  {cpu:.1f} s -> {args.seconds / cpu:.2f} sim s per cpu s")
    print(f"no cameras: wall {args.seconds / wall_blind:.1f}x, cpu {args.seconds / cpu_blind:.1f}x")
    print("per call (wall / cpu ms), and share of one simulated second:")
    for name, w_, c_, hz in (
        ("front render 160x120", fw, fc, cfg.control_hz),
        ("down render 160x120", dw, dc, cfg.down_hz),
        ("sonar (49 rays)", sw, sc, cfg.sonar_hz),
    ):
        print(f"  {name:22s} {w_ * 1e3:6.2f} / {c_ * 1e3:6.2f}   x{hz:g}/s = {c_ * hz:.3f} cpu s")
    cam_share = fc * cfg.control_hz + dc * cfg.down_hz
    print(f"  cameras / whole run (cpu): {cam_share / (cpu / args.seconds):.0%}")


if __name__ == "__main__":
    main()
