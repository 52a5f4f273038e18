"""Synthetic lakes for the train tests: tiny JPEG frames whose labels are learnable.

Each step's image is a dark-blue frame with a bright blob. In a ``bc`` lake the blob's
horizontal position gives the yaw class (left of centre: turn left, positive) and its
vertical position the pitch class. In a ``gc`` lake the blob's horizontal position is random
(the image says nothing about yaw) and the robot turns by 0.3 rad per yaw class before each
1 m step, so the hindsight goal's bearing carries the yaw class.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from storage import Lake  # noqa: E402

torch.set_num_threads(1)

H, W = 48, 64
STEP_M = 1.0
TURN_RAD = 0.3


def blob_image(u: float, v: float, rng: np.random.Generator) -> np.ndarray:
    """A (H, W, 3) BGR frame with a bright blob at relative position (u, v) in [0, 1]."""
    img = np.empty((H, W, 3), np.float32)
    img[:] = (90, 60, 20)
    img += rng.normal(0, 6, img.shape)
    yy, xx = np.mgrid[0:H, 0:W]
    cx, cy = 4 + u * (W - 8), 4 + v * (H - 8)
    blob = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 3.0**2))
    img += blob[..., None] * np.array([150, 190, 220], np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def _jpeg(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def build_lake(
    root: Path, *, kind: str, seed: int = 0, n_logs: int = 2, n_segments: int = 5, steps: int = 24
) -> Path:
    """Write samples, frames, splits (by segment) and goals (tau 2) for a synthetic task."""
    from pipelines.relabel.sampler import GoalSampler
    from pipelines.relabel.splits import assign_splits

    rng = np.random.default_rng(seed)
    lake = Lake(root)
    all_samples = []
    for li in range(n_logs):
        log_id = f"{seed:04x}{li:012x}"
        rows: dict[str, list] = {c: [] for c in ("t_ns", "frame_idx", "yaw_class", "pitch_class", "x", "y", "yaw", "segment_id", "step")}  # fmt: skip
        images = []
        t = 1_700_000_000_000_000_000 + li * 10**12
        fi = 0
        for seg in range(n_segments):
            x, y, hd = 0.0, 0.0, rng.uniform(-np.pi, np.pi)
            for st in range(steps):
                cy, cp = int(rng.integers(-3, 4)), int(rng.integers(-3, 4))
                u = (3 - cy) / 6 if kind == "bc" else rng.uniform(0, 1)
                u = float(np.clip(u + rng.normal(0, 0.03), 0, 1))
                v = float(np.clip((3 - cp) / 6 + rng.normal(0, 0.03), 0, 1))
                images.append(_jpeg(blob_image(u, v, rng)))
                for c, val in zip(rows, (t, fi, cy, cp, x, y, hd, seg, st), strict=True):
                    rows[c].append(val)
                hd = float(np.angle(np.exp(1j * (hd + TURN_RAD * cy))))
                x, y = x + STEP_M * np.cos(hd), y + STEP_M * np.sin(hd)
                t += 166_666_667
                fi += 1
            t += 10**10
        n = len(images)
        samples = pl.DataFrame(rows).with_columns(
            pl.lit(log_id).alias("log_id"),
            pl.lit(0.0).alias("z"),
            pl.lit(0.05).alias("sigma_xy"),
            pl.lit(True).alias("quality_ok"),
        )
        frames = {
            "log_id": [log_id] * n,
            "camera": ["front"] * n,
            "t_ns": rows["t_ns"],
            "frame_idx": rows["frame_idx"],
            "width": [W] * n,
            "height": [H] * n,
            "encoding": ["jpeg"] * n,
            "image": images,
        }
        with lake.transaction() as tx:
            tx.write("samples", log_id, samples)
            tx.write("frames", log_id, frames)
        all_samples.append(samples)
    samples = pl.concat(all_samples, how="diagonal")
    sid, table = assign_splits(samples, by="segment", val_fraction=0.2, seed=seed)
    lake.write_partition("splits", sid, table)
    goals = GoalSampler(samples, tau=2, seed=seed).frame(0)
    for log_id in goals["log_id"].unique().sort().to_list():
        lake.write_partition("goals", log_id, goals.filter(pl.col("log_id") == log_id))
    return root


@pytest.fixture(scope="session")
def bc_lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_lake(tmp_path_factory.mktemp("bc_lake"), kind="bc")


@pytest.fixture(scope="session")
def gc_lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_lake(tmp_path_factory.mktemp("gc_lake"), kind="gc", seed=1, n_segments=8)


@pytest.fixture()
def lake_factory(tmp_path: Path) -> Callable[..., Path]:
    def make(**kw: object) -> Path:
        return build_lake(tmp_path / "lake", **kw)  # type: ignore[arg-type]

    return make
