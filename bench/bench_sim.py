"""Simulation speed: simulated seconds per CPU (and wall) second on one core, every sensor on,
default resolutions (160x120 cameras), writing a real MCAP log; beside it, in the same run, the
same swim without cameras (the ratio shows what rendering costs), and each camera's cost per
frame at poses of the run.

    .venv/bin/python bench/bench_sim.py [--seconds 20] [--reps 2] [--preset surge]

CPU time (process_time) is the figure to read on a shared machine; wall time is printed beside.
Target: >= 3 simulated seconds per second (3x real time) with every sensor on.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipelines.sim import CameraConfig, PinholeCamera, SimConfig, World, render, rotation, swim  # noqa: E402
from pipelines.sim.robot import RobotState  # noqa: E402
from pipelines.sim.sensors import SensorSuite  # noqa: E402


def _run(world: World, seconds: float, cfg: SimConfig) -> tuple[float, float, int]:
    """(wall s, cpu s, log bytes) of one full run writing an MCAP log."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        w0, c0 = time.perf_counter(), time.process_time()
        swim(world, seed=1, seconds=seconds, out=out, config=cfg)
        return time.perf_counter() - w0, time.process_time() - c0, out.stat().st_size


def _timed(fn: Callable[[int], object], n: int) -> tuple[float, float]:
    """Mean (wall, cpu) seconds per call of ``fn(i)``, i = 0..n-1."""
    w0, c0 = time.perf_counter(), time.process_time()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - w0) / n, (time.process_time() - c0) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--preset", default="surge")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    w0 = time.perf_counter()
    world = World.from_preset(args.preset, 1)
    build = time.perf_counter() - w0
    cfg = SimConfig()
    blind_cfg = SimConfig(render_front=False, render_down=False)
    sec = args.seconds
    full: list[tuple[float, float, int]] = []
    blind: list[tuple[float, float, int]] = []
    for rep in range(args.reps):  # alternate, so that load changes hit both alike
        for cameras in (True, False) if rep % 2 == 0 else (False, True):
            (full if cameras else blind).append(_run(world, sec, cfg if cameras else blind_cfg))

    print(f"world build ({args.preset}, {world.n}x{world.n} cells): {build:.2f} s")
    print(f"{sec:.0f} simulated s x {args.reps} reps, writing MCAP logs:")

    def line(name: str, runs: list[tuple[float, float, int]]) -> float:
        cpu = [sec / c for _, c, _ in runs]
        wall = [sec / w for w, _, _ in runs]
        print(
            f"  {name:22s} {statistics.median(cpu):6.2f} sim s per cpu s "
            f"(runs {', '.join(f'{x:.2f}' for x in cpu)}); "
            f"{statistics.median(wall):6.2f} per wall s; log {runs[0][2] / 1e6:.1f} MB"
        )
        return statistics.median(cpu)

    x_full = line("every sensor on", full)
    x_blind = line("cameras off", blind)
    print(
        f"  cameras cost {1 - x_full / x_blind:.0%} of the CPU time (ratio {x_blind / x_full:.1f}x)"
    )
    print(f"  target >= 3 sim s per s: {'met' if x_full >= 3 else 'MISSED'} (cpu)")

    # per frame, at poses and attitudes of a run
    run = swim(world, seed=1, seconds=sec, config=blind_cfg)
    poses = run.trajectory[:: max(1, len(run.trajectory) // 20)]
    atts = [rotation(0.5 + 0.3 * i, (-0.4, 0.0, 0.3, 0.0)[i % 4]) for i in range(len(poses))]
    n = len(poses)
    suite = SensorSuite(world, cfg, np.random.default_rng(0))
    st = RobotState(0.0, poses[0], 0.5, 0.0, 0.0, 0.0)
    sw, sc = _timed(lambda i: suite.sonar(st), 50)
    print("per frame, cpu ms (wall ms), and cpu s per simulated second:")
    for cam, hz in (
        (PinholeCamera.make("front", CameraConfig()), cfg.control_hz),
        (PinholeCamera.make("down", CameraConfig()), cfg.down_hz),
    ):
        w_, c_ = _timed(lambda i, cam=cam: render(world, cam, poses[i % n], atts[i % n]), n)
        print(
            f"  {cam.name:5s} render 160x120 {c_ * 1e3:6.2f} ({w_ * 1e3:6.2f})  at {hz:g} Hz: {c_ * hz:.3f}"
        )
    print(f"  sonar (49 rays)       {sc * 1e3:6.2f} ({sw * 1e3:6.2f})  at {cfg.sonar_hz:g} Hz")


if __name__ == "__main__":
    main()
