"""Training throughput through the real data pipeline vs the model alone, and MC latency.

    .venv/bin/python bench/bench_train.py [--steps 12] [--threads 2] [--workers 0] [--cached]

1. Images/s of the training step (``pipelines.train.run.train_step``; ResNet-18, 96x128,
   batch 32, the paper preset) on ready tensors, against the same step fed the way a training
   epoch feeds it: lake -> ``PolicyDataset`` -> ``epoch_batches``/``epoch_loader`` (the
   objects ``run_train`` uses): JPEG decode (in the DCT domain at 1/2, 1/4 or 1/8 scale when
   the frame is that much larger than the target) + resize + seeded augmentation +
   collation. Paths, each paired step by step with a step on ready tensors (ABBA order) so
   that load from other users of the machine hits both alike:

   - ``control (A/A)``: ready tensors on both sides, the noise floor of the measurement;
   - ``640x480 uncached``: a real camera's frames, every image decoded (an epoch with
     ``cache_images`` off, or the first epoch with it on) -- the path the target is for;
   - ``160x120 uncached``: the simulator's default front camera;
   - ``640x480 cached`` (``--cached``): later epochs with ``cache_images`` on.

   Printed per path: images/s of both sides and the pipeline's cost ``1 - full/model``
   (target <= 10%) by total time and as the median over pairs, and the loader's wait per
   image and share of the loop (the direct measurement, undisturbed by step-time noise).
   On a loaded 2-core machine single steps vary by 2-5x; read the control line first.
2. Inference latency of 20 Monte Carlo samples: one backbone pass + 20 head samples vs 20
   full passes (a batch of 20 copies), against the 6 Hz control budget (166.7 ms).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipelines.train.config import TrainConfig, preset  # noqa: E402
from pipelines.train.data import PolicyDataset  # noqa: E402
from pipelines.train.lake_io import read_lake_data  # noqa: E402
from pipelines.train.model import build_model  # noqa: E402
from pipelines.train.run import epoch_batches, epoch_loader, train_step  # noqa: E402
from storage import Lake  # noqa: E402


def make_lake(root: Path, n: int, width: int, height: int) -> None:
    """``n`` samples in segments of 32 with JPEG (quality 90) frames of width x height: a
    blurred-noise texture shifted per frame (about 22 kB at 640x480, like the simulator's)."""
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (0, 0), 5)
    if (width, height) != (640, 480):
        base = cv2.resize(base, (width, height), interpolation=cv2.INTER_AREA)
    frames, rows = [], list(range(n))
    for i in rows:
        img = np.roll(base, 7 * i * width // 640, axis=1)
        frames.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    lid = "bench000000000000"
    t = [10**18 + i * 166_666_667 for i in rows]
    with Lake(root).transaction() as tx:
        tx.write("samples", lid, {
            "log_id": [lid] * n, "t_ns": t, "frame_idx": rows,
            "yaw_class": rng.integers(-3, 4, n), "pitch_class": rng.integers(-3, 4, n),
            "x": np.zeros(n), "y": np.zeros(n), "z": np.zeros(n), "yaw": np.zeros(n),
            "segment_id": [i // 32 for i in rows], "step": [i % 32 for i in rows],
        })  # fmt: skip
        tx.write("frames", lid, {
            "log_id": [lid] * n, "camera": ["front"] * n, "t_ns": t, "frame_idx": rows,
            "width": [width] * n, "height": [height] * n, "encoding": ["jpeg"] * n,
            "image": frames,
        })  # fmt: skip


#: the A/A control: ready tensors in the place of the loader, so that its "cost" is the noise
#: of the measurement (other users of the machine), the floor under the figures above it
_AA = "control (A/A)"


def epoch_iter(ds: PolicyDataset, cfg: TrainConfig, epoch: int) -> Iterator[Any]:
    """Batches of epoch ``epoch`` exactly as ``run_train`` iterates them (one process)."""
    ds.set_epoch(epoch)
    batches = epoch_batches(len(ds), cfg.optim.batch_size, 1, cfg.seed, epoch)
    return iter(epoch_loader(ds, batches, 0, 1, cfg.data.num_workers))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=12, help="timed pairs of steps per path")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=0, help="data.num_workers (paper: 0)")
    ap.add_argument("--cached", action="store_true", help="also time the cache_images path")
    ap.add_argument("--mc", type=int, default=20)
    ap.add_argument("--verbose", action="store_true", help="print every step's seconds")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.use_deterministic_algorithms(True)  # as run_train
    cv2.setNumThreads(1)  # as run_train: OpenCV's pool must not compete with torch's threads
    cfg = preset("paper", data={"num_workers": a.workers}, threads=a.threads)
    B = cfg.optim.batch_size
    n = B * (a.steps + 4) * 5 // 4 + 96
    datasets: dict[str, PolicyDataset] = {}
    for w, h in ((640, 480), (160, 120)):
        c = cfg.with_overrides(data={"cache_images": False})
        with tempfile.TemporaryDirectory() as d:
            make_lake(Path(d), n, w, h)
            data = read_lake_data(d, c.data, kind="bc", read_goals=False)
        datasets[f"{w}x{h} uncached"] = PolicyDataset(
            data.train, c.data, c.augment, seed=0, goal_mode="none"
        )
        if w == 640 and a.cached:
            cached = cfg.with_overrides(data={"cache_images": True})
            ds = PolicyDataset(data.train, cached.data, cached.augment, seed=0, goal_mode="none")
            for _ in epoch_iter(ds, cached, 0):  # epoch 0 fills the cache
                pass
            datasets[f"{w}x{h} cached"] = ds
    model = build_model(cfg.model, 0).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr)
    n_train = len(next(iter(datasets.values())))
    step_no = [0]

    def step(batch: Any) -> None:
        train_step(model, model, opt, cfg, batch, global_batch=B, n_train=n_train, step=step_no[0])
        step_no[0] += 1

    ready_it = epoch_iter(datasets["640x480 uncached"], cfg, 99)
    ready = [next(ready_it) for _ in range(4)]  # ready tensors, made before timing
    its = {k: epoch_iter(ds, cfg, 1) for k, ds in datasets.items()}
    for _ in range(2):  # warm-up: allocator, first loader batches
        step(ready[0])
        for it in its.values():
            step(next(it))

    def timed(k: str, batch_no: int) -> tuple[float, float, float]:
        """(loader wait, step, CPU) seconds of one step fed by path k (or ready tensors)."""
        c0, t0 = time.process_time(), time.perf_counter()
        batch = ready[batch_no % len(ready)] if k in ("model", _AA) else next(its[k])
        t1 = time.perf_counter()
        step(batch)
        t2, c2 = time.perf_counter(), time.process_time()
        return t1 - t0, t2 - t1, c2 - c0

    # each real step is paired with a step on ready tensors right before or after it (ABBA
    # order), so that both see the same load from other users of the machine
    names = [_AA, *its]
    rec: dict[str, list[tuple[tuple[float, float, float], tuple[float, float, float]]]] = {
        k: [] for k in names
    }
    for i in range(a.steps):
        for j, k in enumerate(names[i % len(names) :] + names[: i % len(names)]):
            if (i + j) % 2:
                m = timed("model", i)
                r = timed(k, i)
            else:
                r = timed(k, i)
                m = timed("model", i)
            rec[k].append((m, r))
    print(
        f"training, ResNet-18 96x128 batch {B}, {a.threads} threads, data.num_workers "
        f"{a.workers}, {a.steps} pairs of steps per path (a step on ready tensors beside a step "
        f"fed by a real epoch's loader, ABBA order); img/s by the total time, and the median "
        f"over pairs of the per-pair cost 1 - full/model"
    )
    for k, pairs in rec.items():
        tm = sum(m[0] + m[1] for m, _ in pairs)
        tr = sum(r[0] + r[1] for _, r in pairs)
        wait = sum(r[0] for _, r in pairs)
        cm, cr = sum(m[2] for m, _ in pairs), sum(r[2] for _, r in pairs)
        per_pair = [1 - (m[0] + m[1]) / (r[0] + r[1]) for m, r in pairs]
        if a.verbose:
            print(" ".join(f"{m[1]:.2f}/{r[0]:.2f}+{r[1]:.2f}" for m, r in pairs))
        n_img = len(pairs) * B
        print(
            f"  {k:18s}: model alone {n_img / tm:5.1f} img/s, real epoch {n_img / tr:5.1f} img/s "
            f"-> pipeline cost {100 * (1 - tm / tr):5.1f}% (median per pair "
            f"{100 * statistics.median(per_pair):5.1f}%); loader wait "
            f"{1e3 * wait / n_img:.2f} ms/img = {100 * wait / tr:.1f}% of the real loop; "
            f"CPU s {100 * (cr / cm - 1):+.1f}%"
        )
    print("  target: pipeline cost <= 10%")

    model.eval()
    x = ready[0][0][:1]
    with torch.no_grad():
        for _ in range(2):
            model(x, None, None, n_samples=a.mc)
            model(x.expand(a.mc, -1, -1, -1), None, None, n_samples=1)

        def timeit(f: object, reps: int = 7) -> float:
            ts = []
            for _ in range(reps):
                t = time.perf_counter()
                f()  # type: ignore[operator]
                ts.append(time.perf_counter() - t)
            return float(np.median(ts)) * 1e3

        shared = timeit(lambda: model(x, None, None, n_samples=a.mc))
        full = timeit(
            lambda: model(x.expand(a.mc, -1, -1, -1).contiguous(), None, None, n_samples=1)
        )
        one = timeit(lambda: model(x, None, None, n_samples=1))
    budget = 1e3 / 6
    print(f"inference, {a.mc} MC samples at 96x128 (median of 7), budget {budget:.1f} ms (6 Hz)")
    print(f"  one pass, 1 sample            : {one:7.1f} ms")
    print(
        f"  one backbone + {a.mc} head samples: {shared:7.1f} ms  ({100 * shared / budget:.0f}% of budget)"
    )
    print(
        f"  {a.mc} full passes (batched)     : {full:7.1f} ms  ({100 * full / budget:.0f}% of budget)"
    )
    print(f"  ratio full/shared = {full / shared:.1f}x")


if __name__ == "__main__":
    main()
