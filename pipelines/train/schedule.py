"""Learning-rate schedule: the rate of each optimiser step as a function of the step alone."""

from __future__ import annotations

import math

from pipelines.train.config import OptimConfig

__all__ = ["lr_at", "steps_per_epoch"]


def steps_per_epoch(n_train: int, batch_size: int) -> int:
    """Optimiser steps in one epoch of ``n_train`` samples (``run.epoch_batches`` drops the
    remainder)."""
    return max(1, n_train // batch_size)


def lr_at(optim: OptimConfig, step: int, total_steps: int) -> float:
    """Learning rate of optimiser step ``step`` (0-based) of ``total_steps``: ``optim.lr``
    for 'constant'; for 'cosine' it falls from ``lr`` at step 0 to ``lr_min_fraction x lr``
    at the last step's end (torch's CosineAnnealingLR in closed form, per step)."""
    if optim.lr_schedule == "constant":
        return optim.lr
    frac = min(max(step / max(total_steps, 1), 0.0), 1.0)
    f = optim.lr_min_fraction
    return optim.lr * (f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * frac)))
