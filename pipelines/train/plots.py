"""PNG plots of a run: training curves, confusion matrices, reliability diagrams."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_history", "plot_evaluation"]

_CLASSES = list(range(-3, 4))


def plot_history(
    history: list[dict[str, Any]], path: Path, selected_epoch: int | None = None
) -> Path:
    """Train/val loss and val accuracy per epoch; a dotted line marks ``selected_epoch``
    (0-based, the epoch whose weights are the run's model)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    ep = [h["epoch"] + 1 for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    if selected_epoch is not None and selected_epoch >= 0:
        for ax in (a, b):
            ax.axvline(selected_epoch + 1, color="0.5", ls=":", label="model")
    a.plot(ep, [h["train_loss"] for h in history], "o-", label="train")
    a.plot(ep, [h["val_loss"] for h in history], "s-", label="val")
    a.set(xlabel="epoch", ylabel="loss", title="loss")
    a.legend()
    b.plot(ep, [h["val_acc_yaw"] for h in history], "o-", label="yaw")
    b.plot(ep, [h["val_acc_pitch"] for h in history], "s-", label="pitch")
    b.set(xlabel="epoch", ylabel="accuracy", title="validation accuracy", ylim=(0, 1))
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_evaluation(metrics: dict[str, Any], folder: Path) -> list[Path]:
    """Confusion matrices and reliability diagrams of both heads."""
    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, head in zip(axes, ("yaw", "pitch"), strict=True):
        c = np.asarray(metrics[head]["confusion"], float)
        ax.imshow(c / np.maximum(c.sum(1, keepdims=True), 1), vmin=0, vmax=1, cmap="Blues")
        for i in range(7):
            for j in range(7):
                if c[i, j]:
                    ax.text(j, i, int(c[i, j]), ha="center", va="center", fontsize=7)
        ax.set(
            xticks=range(7), yticks=range(7), xticklabels=_CLASSES, yticklabels=_CLASSES,
            xlabel="predicted class", ylabel="true class",
            title=f"{head}: acc {metrics[head]['accuracy']:.2f}",
        )  # fmt: skip
    fig.tight_layout()
    p1 = folder / "confusion.png"
    fig.savefig(p1, dpi=90)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, head in zip(axes, ("yaw", "pitch"), strict=True):
        r = metrics[head]["reliability"]
        n = len(r["count"])
        centres = (np.arange(n) + 0.5) / n
        ax.bar(centres, np.nan_to_num(np.asarray(r["accuracy"], float)), width=1 / n, alpha=0.7)
        ax.plot([0, 1], [0, 1], "k--", lw=1)
        ax.set(
            xlabel="confidence", ylabel="accuracy", xlim=(0, 1), ylim=(0, 1),
            title=f"{head}: ECE {metrics[head]['ece']:.3f}",
        )  # fmt: skip
    fig.tight_layout()
    p2 = folder / "reliability.png"
    fig.savefig(p2, dpi=90)
    plt.close(fig)
    return [p1, p2]
