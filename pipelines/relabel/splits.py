"""Seeded train/validation split by log or by segment (never by frame)."""

from __future__ import annotations

import hashlib
from typing import Literal

import numpy as np
import polars as pl

from pipelines.relabel.errors import InputError

__all__ = ["assign_splits", "split_id_of"]


def split_id_of(assignment: pl.DataFrame) -> str:
    """SHA-256 (16 hex) of the assignment: sorted ``log_id, segment_id, split`` lines."""
    rows = assignment.select("log_id", "segment_id", "split").sort("log_id", "segment_id")
    h = hashlib.sha256()
    for log_id, seg, split in rows.iter_rows():
        h.update(f"{log_id},{seg},{split}\n".encode())
    return h.hexdigest()[:16]


def assign_splits(
    segments: pl.DataFrame,
    *,
    by: Literal["log", "segment"],
    val_fraction: float,
    seed: int,
) -> tuple[str, pl.DataFrame]:
    """Assign every (log_id, segment_id) of ``segments`` to 'train' or 'val'.

    Units (logs, or (log, segment) pairs) are shuffled with PCG64(seed) in sorted order and
    the first ``round(n * val_fraction)`` become validation (at least one where n >= 2 and the
    fraction is positive). With ``by='log'`` all segments of a log share its split. Returns
    ``(split_id, table)`` with the ``splits`` columns.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise InputError(f"val_fraction must be in [0, 1), got {val_fraction}")
    segs = (
        segments.select(pl.col("log_id").cast(pl.String), pl.col("segment_id").cast(pl.Int32))
        .unique()
        .sort("log_id", "segment_id")
    )
    unit_cols = ["log_id"] if by == "log" else ["log_id", "segment_id"]
    units = segs.select(unit_cols).unique().sort(unit_cols)
    n = units.height
    n_val = int(round(n * val_fraction))
    if n >= 2 and val_fraction > 0.0:
        n_val = min(max(n_val, 1), n - 1)
    order = np.random.Generator(np.random.PCG64(seed)).permutation(n)
    is_val = np.zeros(n, bool)
    is_val[order[:n_val]] = True
    units = units.with_columns(pl.Series("split", np.where(is_val, "val", "train"), pl.String))
    table = segs.join(units, on=unit_cols, how="left").sort("log_id", "segment_id")
    sid = split_id_of(table)
    table = table.with_columns(
        pl.lit(sid, pl.String).alias("split_id"),
        pl.lit(seed, pl.Int64).alias("seed"),
        pl.lit(by, pl.String).alias("by"),
    ).select("split_id", "log_id", "segment_id", "split", "seed", "by")
    return sid, table
