"""Offline metrics, pure numpy: accuracy, confusion matrices, expected calibration error."""

from __future__ import annotations

import numpy as np

__all__ = [
    "accuracy",
    "confusion_matrix",
    "expected_calibration_error",
    "entropy",
    "reliability",
    "head_metrics",
]


def accuracy(probs: np.ndarray, labels: np.ndarray) -> float:
    """Fraction of rows whose argmax equals the label index."""
    return float(np.mean(np.argmax(probs, axis=1) == labels)) if len(labels) else float("nan")


def confusion_matrix(pred: np.ndarray, labels: np.ndarray, n_classes: int = 7) -> np.ndarray:
    """Counts ``C[i, j]`` of examples with true class index i predicted as j (int64)."""
    c = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(c, (np.asarray(labels, np.int64), np.asarray(pred, np.int64)), 1)
    return c


def expected_calibration_error(probs: np.ndarray, labels: np.ndarray, n_bins: int = 10) -> float:
    """ECE (Guo et al. 2017) over equal-width confidence bins of (0, 1].

    Confidence is the max probability of a row; bin b holds confidences in
    ``((b-1)/n, b/n]``. ``ECE = sum_b |B_b|/N * |acc(B_b) - conf(B_b)|``.
    """
    conf = probs.max(axis=1)
    correct = (probs.argmax(axis=1) == labels).astype(np.float64)
    b = np.clip(np.ceil(conf * n_bins).astype(np.int64) - 1, 0, n_bins - 1)
    n = len(labels)
    ece = 0.0
    for k in range(n_bins):
        m = b == k
        if m.any():
            ece += m.sum() / n * abs(correct[m].mean() - conf[m].mean())
    return float(ece)


def entropy(probs: np.ndarray) -> np.ndarray:
    """Shannon entropy (nats) of each row."""
    p = np.clip(probs, 1e-12, 1.0)
    out: np.ndarray = -(probs * np.log(p)).sum(axis=-1)
    return out


def reliability(probs: np.ndarray, labels: np.ndarray, n_bins: int = 10) -> dict[str, list[float]]:
    """Per confidence bin (as in :func:`expected_calibration_error`): count, mean confidence,
    accuracy (NaN where empty) - the data of a reliability diagram."""
    conf = probs.max(axis=1)
    correct = (probs.argmax(axis=1) == labels).astype(np.float64)
    b = np.clip(np.ceil(conf * n_bins).astype(np.int64) - 1, 0, n_bins - 1)
    count = np.bincount(b, minlength=n_bins).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mconf = np.bincount(b, conf, n_bins) / count
        macc = np.bincount(b, correct, n_bins) / count
    return {"count": count.tolist(), "confidence": mconf.tolist(), "accuracy": macc.tolist()}


def head_metrics(probs: np.ndarray, labels: np.ndarray, n_bins: int) -> dict[str, object]:
    """Accuracy, ECE, mean entropy, confusion matrix and reliability bins of one head's
    MC-mean predictions (rows of ``probs`` over class indices 0..6 = classes -3..3)."""
    return {
        "accuracy": accuracy(probs, labels),
        "ece": expected_calibration_error(probs, labels, n_bins),
        "mean_entropy": float(entropy(probs).mean()),
        "confusion": confusion_matrix(probs.argmax(axis=1), labels).tolist(),
        "reliability": reliability(probs, labels, n_bins),
    }
