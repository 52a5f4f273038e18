"""Best-epoch selection and early stopping over a run's per-epoch validation history.

A history is the list of per-epoch records of :func:`pipelines.train.run.run_train`
(``val_loss`` in nats, ``val_acc_yaw``/``val_acc_pitch`` in [0, 1]). Only a strict
improvement counts: on ties the earlier epoch is kept, so the choice is deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

__all__ = ["SelectMetric", "metric_value", "score", "best_index", "should_stop"]

SelectMetric = Literal["val_loss", "val_acc", "last"]


def metric_value(record: dict[str, Any], metric: SelectMetric) -> float | None:
    """The epoch's value of ``metric``: validation loss (nats), mean validation accuracy of
    yaw and pitch, or None for 'last'."""
    if metric == "val_loss":
        return float(record["val_loss"])
    if metric == "val_acc":
        return 0.5 * (float(record["val_acc_yaw"]) + float(record["val_acc_pitch"]))
    return None


def score(record: dict[str, Any], metric: SelectMetric) -> float:
    """The epoch's selection score, lower is better (NaN counts as +inf)."""
    v = metric_value(record, metric)
    if v is None:
        v = -float(record["epoch"])
    elif metric == "val_acc":
        v = -v
    return math.inf if math.isnan(v) else v


def best_index(history: Sequence[dict[str, Any]], metric: SelectMetric) -> int:
    """Index of the selected record: the first with the lowest score (the last for 'last')."""
    if not history:
        raise ValueError("empty history: no epoch to select")
    if metric == "last":
        return len(history) - 1
    scores = [score(r, metric) for r in history]
    return scores.index(min(scores))


def should_stop(
    history: Sequence[dict[str, Any]], metric: SelectMetric, patience: int | None
) -> bool:
    """True once the best epoch lies ``patience`` or more epochs before the last one."""
    if patience is None or metric == "last" or not history:
        return False
    return len(history) - 1 - best_index(history, metric) >= patience
