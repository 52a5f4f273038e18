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

__all__ = [
    "decode_image",
    "fit_image",
    "jpeg_size",
    "augment_image",
    "PolicyDataset",
    "item_rng",
    "to_tensor",
    "collate",
]

GoalMode = Literal["none", "resample", "table"]

_SOF = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))
_REDUCED = (
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(height, width) pixels from a JPEG's start-of-frame header; None if ``data`` is not a
    parsable JPEG (e.g. PNG)."""
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return None
    i = 2
    while i + 3 < n:
        if data[i] != 0xFF:
            return None
        m = data[i + 1]
        if m == 0xFF:  # fill byte
            i += 1
            continue
        if m == 0x01 or 0xD0 <= m <= 0xD8:  # markers without a length
            i += 2
            continue
        if m in _SOF:
            if i + 8 >= n:
                return None
            return (data[i + 5] << 8) | data[i + 6], (data[i + 7] << 8) | data[i + 8]
        if m == 0xD9 or m == 0xDA:  # end of image / start of scan before any frame header
            return None
        i += 2 + ((data[i + 2] << 8) | data[i + 3])
    return None


def fit_image(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize (H, W, 3) uint8 to (height, width): INTER_AREA (anti-aliased) when shrinking by
    2x or more, else INTER_LINEAR (at under 2x it samples every input pixel, like INTER_AREA,
    at a fifth of the cost). The one resize of training data and of the policy's input."""
    h0, w0 = img.shape[:2]
    if (h0, w0) == (height, width):
        return img
    interp = cv2.INTER_AREA if h0 >= 2 * height and w0 >= 2 * width else cv2.INTER_LINEAR
    out: np.ndarray = cv2.resize(img, (width, height), interpolation=interp)
    return out


def decode_image(data: bytes, height: int, width: int) -> np.ndarray:
    """JPEG/PNG bytes -> (height, width, 3) uint8 BGR.

    A JPEG at least 2, 4 or 8 times the target size is decoded at 1/2, 1/4 or 1/8 scale in
    the DCT domain (libjpeg's scaled IDCT: an averaging downscale that skips most of the
    decode; 640x480 -> 160x120 costs about a third of the full decode), then
    :func:`fit_image` resizes to the target: 640x480 -> 160x120 -> 128x96. Close to a full
    decode followed by INTER_AREA (PSNR about 54 dB on the simulator's 640x480 frames, where
    a full decode + INTER_LINEAR, which aliases at 5x, gives 49 dB); tests/train check it.
    """
    flag = cv2.IMREAD_COLOR
    size = jpeg_size(data)
    if size is not None:
        h0, w0 = size
        for f, reduced in _REDUCED:
            if -(-h0 // f) >= height and -(-w0 // f) >= width:
                flag = reduced
                break
    buf = np.frombuffer(data, np.uint8)
    img = cv2.imdecode(buf, flag)
    if img is not None and (img.shape[0] < height or img.shape[1] < width):
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)  # header said more than the decoder gave
    if img is None:
        raise DataError("cannot decode a frame image (not JPEG/PNG)")
    return fit_image(img, height, width)


def item_rng(seed: int, epoch: int, item: int, stream: int = 0) -> np.random.Generator:
    """The generator of one item's random choices (PCG64 over (seed, epoch, item, stream))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, epoch, item, stream])))


_LEVELS = np.arange(256, dtype=np.float64)[:, None]


def augment_image(img: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Brightness gain, per-channel colour cast and Gaussian blur; uint8 BGR in and out.

    The gains are applied through a per-channel lookup table (exact: float64 gain, rounded
    and clipped once) and the blur on uint8 (OpenCV's bit-exact 8-bit Gaussian), so the
    result is a deterministic function of (image, rng) at about 0.1 ms for 96x128.
    """
    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    cast = rng.uniform(1 - cfg.colour_cast, 1 + cfg.colour_cast, size=3)
    blur = rng.random() < cfg.blur_prob
    sigma = rng.uniform(0.3, cfg.blur_sigma_max)
    lut = np.clip(_LEVELS * (gain * cast) + 0.5, 0, 255).astype(np.uint8).reshape(256, 1, 3)
    out: np.ndarray = cv2.LUT(np.ascontiguousarray(img), lut)
    if blur:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(sigma))
    return out


def to_tensor(img: np.ndarray) -> Tensor:
    """(H, W, 3) uint8 BGR -> (3, H, W) float32 in [0, 1] (the model's input).

    Converted in numpy (one thread), not with torch ops: a 96x128x3 image is above torch's
    parallel grain size, and on shared cores each small parallel op waits for a second thread
    (measured with 2 torch threads on the loaded 2-core machine: the loader took 6.5-20 ms
    per image with ``.float().div_()`` per item, 0.7-0.9 ms with this and :func:`collate`).
    """
    out = np.empty((3, img.shape[0], img.shape[1]), np.float32)
    np.divide(img.transpose(2, 0, 1), 255, out=out, dtype=np.float32)
    return torch.from_numpy(out)


Item = tuple[Tensor, Tensor, Tensor, Tensor]


def collate(items: list[Item]) -> Item:
    """Stack dataset items into a batch ``(images, goals, yaw_idx, pitch_idx)``; in numpy for
    the reason given in :func:`to_tensor` (equal to torch's default collation)."""
    img = torch.from_numpy(np.stack([it[0].numpy() for it in items]))
    goal = torch.from_numpy(np.stack([it[1].numpy() for it in items]))
    yaw = torch.from_numpy(np.array([int(it[2]) for it in items], np.int64))
    pitch = torch.from_numpy(np.array([int(it[3]) for it in items], np.int64))
    return img, goal, yaw, pitch


class PolicyDataset(Dataset[Item]):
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

    def __getitem__(self, i: int) -> Item:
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
