"""Simulation speed: simulated seconds per CPU (and wall) second on one core, every sensor on,
default resolutions (160x120 cameras), writing a real MCAP log; and the same run with the
pre-fan renderer and ray casters (bench/sim_legacy.py, the code of commit a7a2203), alternated
with the new one in the same process so that the ratio is measured side by side. Also the cost
of each camera per frame, new and old, at poses of the run, and the run without cameras.

    .venv/bin/python bench/bench_sim.py [--seconds 20] [--reps 2] [--preset surge] [--no-legacy]

CPU time (process_time) is the figure to read on a shared machine; wall time is printed beside.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import pipelines.sim.env as sim_env  # noqa: E402
import pipelines.sim.sensors as sim_sensors  # noqa: E402
from pipelines.sim import CameraConfig, PinholeCamera, SimConfig, World, render, rotation, swim  # noqa: E402
from pipelines.sim.sensors import SensorSuite  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sim_legacy  # noqa: E402


@contextmanager
def legacy_code() -> Iterator[None]:
    """Run the simulator with the frozen pre-fan renderer and sonar ray caster."""
    saved = sim_env.render, sim_sensors.cast_rays_steep
    sim_env.render, sim_sensors.cast_rays_steep = sim_legacy.render, sim_legacy.cast_rays_steep
    try:
        yield
    finally:
        sim_env.render, sim_sensors.cast_rays_steep = saved


def _run(world: World, seconds: float, cfg: SimConfig, legacy: bool) -> tuple[float, float, int]:
    """(wall s, cpu s, log bytes) of one full run writing an MCAP log."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        w0, c0 = time.perf_counter(), time.process_time()
        if legacy:
            with legacy_code():
                swim(world, seed=1, seconds=seconds, out=out, config=cfg)
        else:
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
    ap.add_argument("--no-legacy", action="store_true", help="skip the old code's runs")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    w0 = time.perf_counter()
    world = World.from_preset(args.preset, 1)
    build = time.perf_counter() - w0
    cfg = SimConfig()
    sec = args.seconds
    new: list[tuple[float, float, int]] = []
    old: list[tuple[float, float, int]] = []
    for rep in range(args.reps):  # alternate, so that load changes hit both alike
        order = [False, True] if rep % 2 == 0 else [True, False]
        for legacy in order:
            if legacy and args.no_legacy:
                continue
            (old if legacy else new).append(_run(world, sec, cfg, legacy))
    w0, c0 = time.perf_counter(), time.process_time()
    run = swim(world, seed=1, seconds=sec, config=SimConfig(render_front=False, render_down=False))
    wall_blind, cpu_blind = time.perf_counter() - w0, time.process_time() - c0

    print(f"world build ({args.preset}, {world.n}x{world.n} cells): {build:.2f} s")
    print(f"full run, every sensor on, 160x120 cameras: {sec:.0f} sim s x {args.reps} reps")

    def line(name: str, runs: list[tuple[float, float, int]]) -> float:
        cpu = [sec / c for _, c, _ in runs]
        wall = [sec / w for w, _, _ in runs]
        print(
            f"  {name:4s} cpu {statistics.median(cpu):5.2f} sim s per cpu s "
            f"(runs {', '.join(f'{x:.2f}' for x in cpu)}); "
            f"wall {statistics.median(wall):5.2f} sim s per wall s; log {runs[0][2] / 1e6:.1f} MB"
        )
        return statistics.median(cpu)

    x_new = line("new", new)
    if old:
        x_old = line("old", old)
        pairs = [o[1] / n[1] for n, o in zip(new, old, strict=False)]
        print(
            f"  speed-up new/old (cpu, per pair): {', '.join(f'{p:.2f}' for p in pairs)}"
            f"  -> median {statistics.median(pairs):.2f}x (medians {x_new / x_old:.2f}x)"
        )
    print(f"  target >= 3 sim s per s: {'met' if x_new >= 3 else 'MISSED'} (cpu)")
    print(f"no cameras: cpu {sec / cpu_blind:.1f}x, wall {sec / wall_blind:.1f}x")

    # per frame, at poses and attitudes of the run
    poses = run.trajectory[:: max(1, len(run.trajectory) // 20)]
    atts = [rotation(0.5 + 0.3 * i, (-0.4, 0.0, 0.3, 0.0)[i % 4]) for i in range(len(poses))]
    front = PinholeCamera.make("front", CameraConfig())
    down = PinholeCamera.make("down", CameraConfig())
    n = len(poses)
    suite = SensorSuite(world, cfg, np.random.default_rng(0))
    from pipelines.sim.robot import RobotState

    st = RobotState(0.0, poses[0], 0.5, 0.0, 0.0, 0.0)
    sw, sc = _timed(lambda i: suite.sonar(st), 50)
    print("per frame, cpu ms (wall ms), new vs old, and cpu s per simulated second (new):")
    for cam, hz in ((front, cfg.control_hz), (down, cfg.down_hz)):
        fns = {"new": render, "old": sim_legacy.render}
        res = {}
        for k in range(2):  # alternate new and old
            for name in ("new", "old") if k == 0 else ("old", "new"):
                if name == "old" and args.no_legacy:
                    continue
                fn = fns[name]
                w_, c_ = _timed(
                    lambda i, fn=fn, cam=cam: fn(world, cam, poses[i % n], atts[i % n]), n
                )
                res.setdefault(name, []).append((w_, c_))
        cn = min(c for _, c in res["new"])
        wn = min(w for w, _ in res["new"])
        msg = f"  {cam.name:5s} render 160x120  new {cn * 1e3:6.2f} ({wn * 1e3:6.2f})"
        if "old" in res:
            co = min(c for _, c in res["old"])
            wo = min(w for w, _ in res["old"])
            msg += f"  old {co * 1e3:6.2f} ({wo * 1e3:6.2f})  x{co / cn:.2f}"
        print(msg + f"   at {hz:g} Hz: {cn * hz:.3f} cpu s")
    print(f"  sonar (49 rays)        {sc * 1e3:6.2f} ({sw * 1e3:6.2f})   at {cfg.sonar_hz:g} Hz")


if __name__ == "__main__":
    main()
