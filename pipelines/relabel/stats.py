"""Per-table statistics stored beside the data (``_meta/stats/<table>.json``, as LeRobot's
``stats.json``): counts, action-class histograms, goal-range quantiles. Pure."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

__all__ = ["samples_stats", "goals_stats", "QUANTILES"]

QUANTILES = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
_CLASSES = range(-3, 4)


def _num(a: np.ndarray) -> dict[str, Any]:
    a = np.asarray(a, np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"count": 0}
    q = np.quantile(a, QUANTILES)
    return {
        "count": int(a.size),
        "min": float(a.min()),
        "max": float(a.max()),
        "mean": float(a.mean()),
        "std": float(a.std()),
        "quantiles": {
            f"q{int(round(p * 100)):02d}": float(v) for p, v in zip(QUANTILES, q, strict=True)
        },
    }


def _hist(col: pl.Series) -> dict[str, int]:
    counts = np.bincount(col.drop_nulls().cast(pl.Int64).to_numpy() + 3, minlength=7)
    return {str(c): int(counts[c + 3]) for c in _CLASSES}


def samples_stats(samples: pl.DataFrame) -> dict[str, Any]:
    """Counts, class histograms and numeric summaries of ``samples`` rows (all logs)."""
    seg_len = samples.group_by("log_id", "segment_id").len()["len"].to_numpy()
    per_log = {
        r["log_id"]: {"count": r["n"], "segments": r["segments"], "quality_ok": r["ok"]}
        for r in samples.group_by("log_id")
        .agg(
            pl.len().alias("n"),
            pl.col("segment_id").n_unique().alias("segments"),
            pl.col("quality_ok").sum().alias("ok"),
        )
        .sort("log_id")
        .iter_rows(named=True)
    }
    return {
        "count": samples.height,
        "n_logs": len(per_log),
        "n_segments": int(seg_len.size),
        "n_quality_ok": int(samples["quality_ok"].sum()),
        "label_source": {
            str(k): int(v)
            for k, v in samples.group_by("label_source").len().sort("label_source").iter_rows()
        },
        "yaw_class": {"hist": _hist(samples["yaw_class"])},
        "pitch_class": {"hist": _hist(samples["pitch_class"])},
        "segment_length": _num(seg_len),
        **{c: _num(samples[c].to_numpy()) for c in ("x", "y", "z", "yaw", "sigma_xy")},
        "per_log": per_log,
    }


def goals_stats(goals: pl.DataFrame) -> dict[str, Any]:
    """Counts, dt histogram and gx/gy/range/bearing summaries of ``goals`` rows (all logs)."""
    pos = goals.filter(~pl.col("negative"))
    dt = pos["dt_steps"].to_numpy()
    per_log = {}
    for (log_id,), g in sorted(goals.partition_by("log_id", as_dict=True).items()):
        per_log[str(log_id)] = {"count": g.height, "g_range": _num(g["g_range"].to_numpy())}
    return {
        "count": goals.height,
        "n_negative": goals.height - pos.height,
        "dt_steps": {
            **_num(dt),
            # counts of dt = 1, 2, ..., max (positives only)
            "hist": [int(c) for c in np.bincount(dt)[1:]] if dt.size else [],
        },
        **{c: _num(goals[c].to_numpy()) for c in ("gx", "gy", "g_range", "g_bearing")},
        "per_log": per_log,
    }
