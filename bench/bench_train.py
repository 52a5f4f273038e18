"""Training throughput through the real data pipeline vs the model alone, and MC latency.

    .venv/bin/python bench/bench_train.py [--steps 6] [--threads 2]

1. Images/s of a training step (ResNet-18, 96x128, batch 32, the paper preset's model) on
   ready tensors, against the same step fed by the real pipeline (lake -> PolicyDataset:
   JPEG 640x480 decode + INTER_LINEAR resize + augmentation, no image cache): the ratio is
   the data pipeline's cost (target <= 10%).
2. Inference latency of 20 Monte Carlo samples: one backbone pass + 20 head samples vs 20
   full passes (a batch of 20 copies), against the 6 Hz control budget (166.7 ms).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipelines.train.config import preset  # noqa: E402
from pipelines.train.data import PolicyDataset  # noqa: E402
from pipelines.train.lake_io import read_lake_data  # noqa: E402
from pipelines.train.loss import policy_loss  # noqa: E402
from pipelines.train.model import build_model  # noqa: E402
from storage import Lake  # noqa: E402


def make_lake(root: Path, n: int) -> None:
    rng = np.random.default_rng(0)
    frames, rows = [], []
    base = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (0, 0), 5)
    for i in range(n):
        img = np.roll(base, 7 * i, axis=1)
        frames.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
        rows.append(i)
    lid = "bench000000000000"
    t = [10**18 + i * 166_666_667 for i in rows]
    seg = [i // 32 for i in rows]
    with Lake(root).transaction() as tx:
        tx.write("samples", lid, {
            "log_id": [lid] * n, "t_ns": t, "frame_idx": rows,
            "yaw_class": rng.integers(-3, 4, n), "pitch_class": rng.integers(-3, 4, n),
            "x": np.zeros(n), "y": np.zeros(n), "z": np.zeros(n), "yaw": np.zeros(n),
            "segment_id": seg, "step": [i % 32 for i in rows],
        })  # fmt: skip
        tx.write("frames", lid, {
            "log_id": [lid] * n, "camera": ["front"] * n, "t_ns": t, "frame_idx": rows,
            "width": [640] * n, "height": [480] * n, "encoding": ["jpeg"] * n, "image": frames,
        })  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mc", type=int, default=20)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cv2.setNumThreads(1)  # OpenCV's pool must not compete with torch's threads
    cfg = preset("paper", data={"cache_images": False, "val_fraction": 0.2})
    B = cfg.optim.batch_size
    n = B * (a.steps + 1) * 5 // 4 + 64
    with tempfile.TemporaryDirectory() as d:
        make_lake(Path(d), n)
        data = read_lake_data(d, cfg.data, kind="bc", read_goals=False)
    ds = PolicyDataset(data.train, cfg.data, cfg.augment, seed=0, goal_mode="none")
    model = build_model(cfg.model, 0).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    o = cfg.optim

    def step(img: torch.Tensor, yaw: torch.Tensor, pitch: torch.Tensor) -> None:
        yl, pl_ = model(img, None, model.draw_noise(len(img), 1))
        reg = model.regulariser(n_train=len(ds), length_scale=cfg.model.length_scale)
        loss = policy_loss(yl, pl_, yaw, pitch, reg, label_smoothing=o.label_smoothing,
                           lambda_1=o.lambda_1, lambda_2=o.lambda_2).total  # fmt: skip
        opt.zero_grad()
        loss.backward()
        opt.step()

    batches = [list(range(i * B, (i + 1) * B)) for i in range(a.steps + 1)]
    ready = [next(iter(DataLoader(ds, batch_sampler=[b]))) for b in batches[:1]][0]
    step(ready[0], ready[2], ready[3])  # warm-up
    # interleaved, so that load from other users of the machine hits both alike
    t_model = t_full = t_data = 0.0
    it = iter(DataLoader(ds, batch_sampler=batches[1:]))
    for _ in range(a.steps):
        t0 = time.perf_counter()
        step(ready[0], ready[2], ready[3])
        t1 = time.perf_counter()
        img, _, yaw, pitch = next(it)
        t2 = time.perf_counter()
        step(img, yaw, pitch)
        t3 = time.perf_counter()
        t_model += t1 - t0
        t_data += t2 - t1
        t_full += t3 - t1
    ips_model, ips_full = a.steps * B / t_model, a.steps * B / t_full
    print(f"training, ResNet-18 96x128 batch {B}, {a.threads} threads, {a.steps} steps")
    print(f"  model alone on ready tensors : {ips_model:7.1f} img/s")
    print(
        f"  real pipeline (decode 640x480 JPEG + resize + augment, no cache): {ips_full:7.1f} img/s"
    )
    print(f"  data time per image: {1e3 * t_data / (a.steps * B):.2f} ms")
    print(f"  ratio full/model = {ips_full / ips_model:.3f}; pipeline cost = "
          f"{100 * (1 - ips_full / ips_model):.1f}% (data-time share {100 * t_data / t_full:.1f}%; target <= 10%)")  # fmt: skip

    model.eval()
    x = ready[0][:1]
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
