"""Goals per second: the vectorised sampler (and with the goals-table write) vs a per-row loop.

Run: ``.venv/bin/python bench/bench_relabel.py [--samples N] [--tau T] [--k K]``. One core
(POLARS_MAX_THREADS=1, OMP_NUM_THREADS=1); figures are medians of --repeat runs, and the
ratio is measured in the same run. Target: >= 2 million goals/s for the vectorised core.
"""

from __future__ import annotations

import os

os.environ.setdefault("POLARS_MAX_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import random  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipelines.relabel.goals import sample_goals  # noqa: E402
from pipelines.relabel.sampler import GoalSampler  # noqa: E402
from storage import Lake  # noqa: E402


def synthetic(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """n samples of random-walk trajectories cut into segments of 50..500 steps."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(50, 501, n // 50 + 1)
    seg = np.repeat(np.arange(len(lengths)), lengths)[:n].astype(np.int32)
    yaw = np.cumsum(rng.normal(0, 0.05, n))
    x = np.cumsum(0.07 * np.cos(yaw))
    y = np.cumsum(0.07 * np.sin(yaw))
    return x, y, yaw, seg


def loop_goals(x: list[float], y: list[float], yaw: list[float], seg: list[int], tau: int, k: int,
               seed: int) -> list[tuple[int, int, int, float, float, float, float]]:  # fmt: skip
    """The same rule, one row at a time in plain Python (the baseline)."""
    rnd = random.Random(seed)
    n = len(seg)
    out = []
    for i in range(n):
        end = i
        while end + 1 < n and seg[end + 1] == seg[i]:
            end += 1
            if end - i >= tau:
                break
        m = min(tau, end - i)
        if m < 1:
            continue
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        for kk in range(k):
            dt = rnd.randint(1, m)
            j = i + dt
            dx, dy = x[j] - x[i], y[j] - y[i]
            gx, gy = c * dx + s * dy, c * dy - s * dx
            out.append((i, j, kk, gx, gy, math.hypot(gx, gy), math.atan2(gy, gx)))
    return out


def timed(fn, repeat: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    times, res = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=2_000_000)
    ap.add_argument("--loop-samples", type=int, default=100_000)
    ap.add_argument("--tau", type=int, default=60)
    ap.add_argument("--k", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()

    x, y, yaw, seg = synthetic(a.samples)
    t_vec, b = timed(lambda: sample_goals(x, y, yaw, seg, tau=a.tau, k=a.k, seed=1), a.repeat)
    n_vec = len(b)  # type: ignore[arg-type]

    m = a.loop_samples
    lx, ly, lyaw, lseg = x[:m].tolist(), y[:m].tolist(), yaw[:m].tolist(), seg[:m].tolist()
    t_loop, res = timed(lambda: loop_goals(lx, ly, lyaw, lseg, a.tau, a.k, 1), 1)
    n_loop = len(res)  # type: ignore[arg-type]
    t_vec_same, b_same = timed(
        lambda: sample_goals(x[:m], y[:m], yaw[:m], seg[:m], tau=a.tau, k=a.k, seed=1), a.repeat
    )

    # with the table: goals rows (log_id, t_ns, ...) built and written as a lake partition
    n = a.samples
    samples = pl.DataFrame(
        {
            "log_id": ["0123456789abcdef"] * n,
            "t_ns": np.arange(n, dtype=np.int64) * 166_666_667,
            "frame_idx": np.arange(n, dtype=np.int64),
            "x": x, "y": y, "yaw": yaw, "segment_id": seg,
            "quality_ok": np.ones(n, bool),
        }
    ).with_columns(pl.int_range(pl.len(), dtype=pl.Int32).over("segment_id").alias("step"))  # fmt: skip
    sampler = GoalSampler(samples, tau=a.tau, seed=1, k=a.k)
    with tempfile.TemporaryDirectory() as d:
        lake = Lake(d)
        t_frame, frame = timed(lambda: sampler.frame(0), a.repeat)
        t_write, _ = timed(lambda: lake.write_partition("goals", "0123456789abcdef", frame), 1)
        size = sum(Path(f).stat().st_size for f in lake.files("goals"))

    rate = lambda g, t: g / t / 1e6  # noqa: E731
    print(
        f"relabel bench: {a.samples:,} samples, tau {a.tau}, k {a.k}, one core, median of {a.repeat}"
    )
    print(
        f"  vectorised sample_goals   {n_vec:>12,} goals  {t_vec * 1e3:8.1f} ms  {rate(n_vec, t_vec):7.2f} M goals/s"
    )
    print(
        f"  draw + goals rows         {n_vec:>12,} goals  {t_frame * 1e3:8.1f} ms  {rate(n_vec, t_frame):7.2f} M goals/s"
    )
    print(
        f"  + Parquet write (lake)    {n_vec:>12,} goals  {(t_frame + t_write) * 1e3:8.1f} ms  {rate(n_vec, t_frame + t_write):7.2f} M goals/s  ({size / 1e6:.1f} MB)"
    )
    print(
        f"  per-row Python loop       {n_loop:>12,} goals  {t_loop * 1e3:8.1f} ms  {rate(n_loop, t_loop):7.2f} M goals/s  (first {m:,} samples)"
    )
    print(
        f"  vectorised, same samples  {len(b_same):>12,} goals  {t_vec_same * 1e3:8.1f} ms  {rate(len(b_same), t_vec_same):7.2f} M goals/s"
    )  # type: ignore[arg-type]
    print(
        f"  ratio vectorised / loop (same {m:,} samples): {(len(b_same) / t_vec_same) / (n_loop / t_loop):.0f}x"
    )  # type: ignore[arg-type]
    print(
        f"  ratio vectorised / loop (full run vs loop):   {(n_vec / t_vec) / (n_loop / t_loop):.0f}x"
    )
    print(
        f"  target >= 2 M goals/s (vectorised core): {'met' if rate(n_vec, t_vec) >= 2 else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
