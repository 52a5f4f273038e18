"""Torch dataset over a :class:`SampleSet`: JPEG decoding with OpenCV, seeded augmentations,
and per-epoch hindsight goals (relabel's sampler) or the materialised `goals` table.

Every random choice is a function of (seed, epoch, item), never of worker or process state,
so results do not depend on ``num_workers`` nor on how DDP splits a batch.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
import polars as pl
import torch
from torch import Tensor
from torch.utils.data import Dataset

from pipelines.train.config import AugmentConfig, DataConfig
from pipelines.train.errors import DataError
from pipelines.train.lake_io import SampleSet

__all__ = ["decode_image", "augment_image", "PolicyDataset", "item_rng", "to_tensor"]

GoalMode = Literal["none", "resample", "table"]


def decode_image(data: bytes, height: int, width: int) -> np.ndarray:
    """JPEG/PNG bytes -> (height, width, 3) uint8 BGR, resized with INTER_LINEAR."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError("cannot decode a frame image (not JPEG/PNG)")
    if img.shape[:2] != (height, width):
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_LINEAR)
    return img


def item_rng(seed: int, epoch: int, item: int, stream: int = 0) -> np.random.Generator:
    """The generator of one item's random choices (PCG64 over (seed, epoch, item, stream))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, epoch, item, stream])))


def augment_image(img: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Brightness gain, per-channel colour cast and Gaussian blur; uint8 BGR in and out."""
    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    cast = rng.uniform(1 - cfg.colour_cast, 1 + cfg.colour_cast, size=3)
    blur = rng.random() < cfg.blur_prob
    sigma = rng.uniform(0.3, cfg.blur_sigma_max)
    out: np.ndarray = img.astype(np.float32) * (gain * cast).astype(np.float32)
    if blur:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(sigma))
    res: np.ndarray = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    return res


def to_tensor(img: np.ndarray) -> Tensor:
    """(H, W, 3) uint8 BGR -> (3, H, W) float32 in [0, 1] (the model's input)."""
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float().div_(255.0)


class PolicyDataset(Dataset[tuple[Tensor, Tensor, Tensor, Tensor]]):
    """Items ``(image (3,H,W) float, goal (2,) float metres, yaw_idx, pitch_idx)``.

    ``goal_mode``: 'none' (bc: goal zeros), 'resample' (fresh goals every epoch from
    ``GoalSampler.draw(epoch_key)``), 'table' (the set's materialised goals). Call
    :meth:`set_epoch` before each epoch; the item list may change length between epochs.
    """

    def __init__(
        self,
        samples: SampleSet,
        data_cfg: DataConfig,
        augment: AugmentConfig | None,
        *,
        seed: int,
        goal_mode: GoalMode,
        epoch_offset: int = 1,
    ) -> None:
        self.samples = samples
        self.h, self.w = data_cfg.image_height, data_cfg.image_width
        self.augment = augment if augment is not None and augment.enabled else None
        self.seed = seed
        self.goal_mode = goal_mode
        self.cache: dict[int, np.ndarray] | None = {} if data_cfg.cache_images else None
        self.yaw = samples.yaw_idx
        self.pitch = samples.pitch_idx
        self.epoch = -1
        self.epoch_offset = epoch_offset
        self._sampler = None
        if goal_mode == "resample":
            from pipelines.relabel.sampler import GoalSampler

            self._sampler = GoalSampler(
                samples.frame,
                tau=data_cfg.tau,
                seed=seed,
                negative_fraction=data_cfg.negative_fraction,
                include_low_quality=not data_cfg.require_quality_ok,
            )
            order = self._sampler.samples.select("log_id", "t_ns")
            if not order.equals(samples.frame.select("log_id", "t_ns")):
                raise DataError("samples must be sorted by (log_id, segment_id, step)")
        elif goal_mode == "table" and samples.goals is None:
            raise DataError("goal_mode 'table' needs the materialised goals of the set")
        self.rows = np.arange(len(samples), dtype=np.int64)
        self.goals = np.zeros((len(samples), 2), np.float32)
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Select epoch ``epoch``'s items (goals drawn with key ``epoch + epoch_offset``)."""
        if epoch == self.epoch:
            return
        self.epoch = epoch
        if self.goal_mode == "resample":
            assert self._sampler is not None
            b = self._sampler.draw(epoch + self.epoch_offset)
            self.rows = b.src.astype(np.int64)
            self.goals = np.stack([b.gx, b.gy], axis=1).astype(np.float32)
        elif self.goal_mode == "table":
            g = self.samples.goals
            assert isinstance(g, pl.DataFrame)
            self.rows = g["row"].to_numpy().astype(np.int64)
            self.goals = np.stack([g["gx"].to_numpy(), g["gy"].to_numpy()], 1).astype(np.float32)
        if len(self.rows) == 0:
            raise DataError(f"epoch {epoch}: no training items (no sample has a goal)")

    def __len__(self) -> int:
        return len(self.rows)

    def image(self, row: int) -> np.ndarray:
        """Decoded, resized image of sample ``row`` (cached when configured)."""
        if self.cache is not None and row in self.cache:
            return self.cache[row]
        img = decode_image(self.samples.jpeg[row], self.h, self.w)
        if self.cache is not None:
            self.cache[row] = img
        return img

    def __getitem__(self, i: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        row = int(self.rows[i])
        img = self.image(row)
        goal = self.goals[i].copy()
        yaw, pitch = int(self.yaw[row]), int(self.pitch[row])
        if self.augment is not None:
            rng = item_rng(self.seed, self.epoch, i)
            img = augment_image(img, self.augment, rng)
            if self.augment.hflip and rng.random() < 0.5:
                img = img[:, ::-1]
                yaw = 6 - yaw
                goal[1] = -goal[1]
        return to_tensor(img), torch.from_numpy(goal), torch.tensor(yaw), torch.tensor(pitch)
