"""Goals over ``samples`` rows: the training loader's per-epoch sampler and the goals table.

Both call :func:`pipelines.relabel.goals.sample_goals` once per log with the seed
``goal_seed(seed, log_id, epoch)``; the materialised ``goals`` table is epoch 0, so
``GoalSampler(...).draw(0)`` reproduces it exactly.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from pipelines.relabel.errors import InputError
from pipelines.relabel.goals import GoalBatch, goal_seed, sample_goals

__all__ = ["GoalSampler", "goals_frame"]

_NEEDED = ("log_id", "t_ns", "frame_idx", "x", "y", "yaw", "segment_id", "step", "quality_ok")


class GoalSampler:
    """Draws fresh hindsight goals for every epoch over samples of one or more logs.

    ``samples`` is a ``samples`` table (any subset of its logs or segments, e.g. the train
    split). It is sorted by (log_id, segment_id, step) and kept as :attr:`samples`; the
    ``src``/``dst`` of every batch index its rows. Negatives come from another segment of
    the same log. Deterministic in (samples, tau, k, seed, epoch).
    """

    def __init__(
        self,
        samples: pl.DataFrame,
        *,
        tau: int,
        seed: int,
        k: int = 1,
        negative_fraction: float = 0.0,
        include_low_quality: bool = False,
    ) -> None:
        missing = [c for c in _NEEDED if c not in samples.columns]
        if missing:
            raise InputError(f"GoalSampler: samples lack column(s) {missing}")
        self.samples = samples.sort("log_id", "segment_id", "step")
        self.tau, self.seed, self.k = tau, seed, k
        self.negative_fraction = negative_fraction
        self.include_low_quality = include_low_quality
        logs = self.samples["log_id"].to_numpy()
        starts: list[int] = (
            np.flatnonzero(np.r_[True, logs[1:] != logs[:-1]]).tolist() if len(logs) else []
        )
        bounds = [*starts, len(logs)]
        self._logs = [(str(logs[s]), s, e) for s, e in zip(bounds[:-1], bounds[1:], strict=True)]
        self._x = self.samples["x"].to_numpy().astype(np.float64)
        self._y = self.samples["y"].to_numpy().astype(np.float64)
        self._yaw = self.samples["yaw"].to_numpy().astype(np.float64)
        self._seg = self.samples["segment_id"].to_numpy()
        self._ok = self.samples["quality_ok"].fill_null(False).to_numpy().astype(bool)

    @property
    def log_ids(self) -> list[str]:
        return [lg for lg, _, _ in self._logs]

    def draw(self, epoch: int = 0) -> GoalBatch:
        """Goals for ``epoch`` (src/dst index :attr:`samples`), ordered by (row, k)."""
        batches, offsets = [], []
        for log_id, s, e in self._logs:
            batches.append(
                sample_goals(
                    self._x[s:e],
                    self._y[s:e],
                    self._yaw[s:e],
                    self._seg[s:e],
                    tau=self.tau,
                    k=self.k,
                    seed=goal_seed(self.seed, log_id, epoch),
                    eligible=None if self.include_low_quality else self._ok[s:e],
                    negative_fraction=self.negative_fraction,
                )
            )
            offsets.append(s)
        return GoalBatch.concat(batches, offsets)

    def frame(self, epoch: int = 0) -> pl.DataFrame:
        """The goals of ``epoch`` as ``goals`` table rows (all logs)."""
        return goals_frame(self.samples, self.draw(epoch), tau=self.tau, seed=self.seed)


def goals_frame(samples: pl.DataFrame, batch: GoalBatch, *, tau: int, seed: int) -> pl.DataFrame:
    """``goals`` rows for ``batch`` drawn over ``samples`` (src/dst index its rows)."""
    src = pl.Series(batch.src)
    dst = pl.Series(batch.dst)
    s = samples.select("log_id", "t_ns", "frame_idx", "segment_id", "step")
    a = s[src]
    b = s[dst]
    return pl.DataFrame(
        {
            "log_id": a["log_id"],
            "t_ns": a["t_ns"],
            "frame_idx": a["frame_idx"],
            "segment_id": a["segment_id"],
            "step": a["step"],
            "k": pl.Series(batch.k, dtype=pl.Int32),
            "goal_t_ns": b["t_ns"],
            "goal_frame_idx": b["frame_idx"],
            "goal_segment_id": b["segment_id"],
            "dt_steps": pl.Series(batch.dt_steps, dtype=pl.Int32),
            "gx": batch.gx,
            "gy": batch.gy,
            "g_range": batch.g_range,
            "g_bearing": batch.g_bearing,
            "negative": batch.negative,
            "tau": pl.repeat(tau, len(batch), dtype=pl.Int32, eager=True),
            "seed": pl.repeat(seed, len(batch), dtype=pl.Int64, eager=True),
        }
    )
