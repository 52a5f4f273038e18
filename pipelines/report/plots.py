"""PNG figures of the report (matplotlib, Agg backend); each function saves one file.

Time axes are seconds from the log's start; positions metres in the log's world frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pipelines.report.data import LogData, RunData  # noqa: E402
from pipelines.report.stats import Ate, SensorStats, false_stretches  # noqa: E402

__all__ = [
    "plot_sensors",
    "plot_vo",
    "plot_trajectory",
    "plot_training",
    "plot_calibration",
    "plot_accuracy",
    "plot_closed_loop",
]

_DPI = 80


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI, format="png")
    plt.close(fig)
    return path


def plot_sensors(stats: list[SensorStats], t0_ns: int, t1_ns: int, path: Path) -> Path:
    """One bar per sensor over the log's span, its gaps in red, its rate in the label."""
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(stats) + 1.2))
    span = max(t1_ns - t0_ns, 1) / 1e9
    for i, s in enumerate(stats):
        ax.broken_barh([(0, span)], (i - 0.35, 0.7), color="#9ecae1")
        gaps = [((a - t0_ns) / 1e9, (b - a) / 1e9) for a, b in s.gaps]
        if gaps:
            ax.broken_barh(gaps, (i - 0.35, 0.7), color="#d62728")
    ax.set_yticks(range(len(stats)))
    ax.set_yticklabels([f"{s.name} ({s.rate_hz:.1f} Hz)" for s in stats])
    ax.set(xlabel="time since log start (s)", xlim=(0, span), title="sensor streams (red: gaps)")
    ax.invert_yaxis()
    return _save(fig, path)


def plot_vo(d: LogData, t0_ns: int, path: Path) -> Path:
    """VO inliers per keyframe with outage stretches (untracked keyframes) shaded."""
    assert d.vo_t is not None and d.vo_tracked is not None
    fig, ax = plt.subplots(figsize=(8, 2.6))
    t = (d.vo_t - t0_ns) / 1e9
    if d.vo_inliers is not None:
        ax.plot(t, d.vo_inliers, ".-", ms=3, lw=0.8, label="inliers")
    for a, b in false_stretches(d.vo_t, d.vo_tracked):
        ax.axvspan((a - t0_ns) / 1e9, max((b - t0_ns) / 1e9, (a - t0_ns) / 1e9 + 0.05),
                   color="#d62728", alpha=0.3)  # fmt: skip
    ax.set(xlabel="time since log start (s)", ylabel="inliers", title="VO (red: outages)")
    return _save(fig, path)


def plot_trajectory(d: LogData, ate: Ate | None, path: Path) -> Path:
    """Smoothed trajectory over the world (x east, y north), with ground truth if any."""
    assert d.poses_xyz is not None
    fig, ax = plt.subplots(figsize=(5.5, 5))
    p = d.poses_xyz
    if ate is not None and d.gt_xyz is not None:
        g = d.gt_xyz - np.asarray(ate.offset_m)
        ax.plot(g[:, 0], g[:, 1], "k--", lw=1, label="ground truth (aligned)")
    ax.plot(p[:, 0], p[:, 1], "-", color="#1f77b4", lw=1.4, label="smoothed")
    if d.poses_vo_ok is not None and (~d.poses_vo_ok).any():
        bad = ~d.poses_vo_ok
        ax.plot(p[bad, 0], p[bad, 1], ".", color="#d62728", ms=2, label="no VO")
    ax.plot(p[:1, 0], p[:1, 1], "go", ms=6, label="start")
    title = "trajectory" + (f" (ATE {ate.rmse_m:.2f} m)" if ate is not None else "")
    ax.set(xlabel="x east (m)", ylabel="y north (m)", title=title, aspect="equal")
    ax.legend(fontsize=7, loc="best")
    return _save(fig, path)


def plot_training(run: RunData, path: Path) -> Path:
    """Loss and validation accuracy per epoch of a training run."""
    hist: list[dict[str, Any]] = list(run.metrics.get("history", []))
    ep = [int(h.get("epoch", i)) + 1 for i, h in enumerate(hist)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3))
    for k, m in (("train_loss", "o-"), ("val_loss", "s-")):
        a.plot(ep, [h.get(k, np.nan) for h in hist], m, label=k.split("_")[0])
    a.set(xlabel="epoch", ylabel="loss", title="loss")
    a.legend()
    for k, m in (("val_acc_yaw", "o-"), ("val_acc_pitch", "s-")):
        b.plot(ep, [h.get(k, np.nan) for h in hist], m, label=k.rsplit("_", 1)[1])
    b.set(xlabel="epoch", ylabel="accuracy", ylim=(0, 1), title="validation accuracy")
    b.legend()
    return _save(fig, path)


def plot_calibration(run: RunData, path: Path) -> Path:
    """Reliability diagrams of the yaw and pitch heads (accuracy against confidence)."""
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax, head in zip(axes, ("yaw", "pitch"), strict=True):
        rel = run.metrics.get(head, {}).get("reliability", {})
        conf = np.asarray(rel.get("confidence", []), float)
        acc = np.asarray(rel.get("accuracy", []), float)
        ax.plot([0, 1], [0, 1], "k:", lw=1)
        ok = np.isfinite(conf) & np.isfinite(acc)
        ax.plot(conf[ok], acc[ok], "o-")
        ece = run.metrics.get(head, {}).get("ece", float("nan"))
        ax.set(xlabel="confidence", ylabel="accuracy", xlim=(0, 1), ylim=(0, 1),
               title=f"{head} (ECE {ece:.3f})")  # fmt: skip
    return _save(fig, path)


def plot_accuracy(runs: list[RunData], path: Path) -> Path:
    """Yaw and pitch accuracy of every run that has them."""
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(runs) + 2), 3))
    x = np.arange(len(runs))
    for off, head in ((-0.2, "yaw"), (0.2, "pitch")):
        ax.bar(x + off, [r.metrics.get(head, {}).get("accuracy", 0.0) for r in runs], 0.4,
               label=head)  # fmt: skip
    ax.set_xticks(x)
    ax.set_xticklabels([r.run_id[:12] for r in runs], rotation=20, fontsize=7)
    ax.set(ylabel="accuracy", ylim=(0, 1), title="accuracy per run")
    ax.legend()
    return _save(fig, path)


def plot_closed_loop(rows: list[tuple[str, float, int]], path: Path) -> Path:
    """Success rate per (policy, mission) group; ``rows`` are (label, rate, episodes)."""
    fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(rows) + 2), 3))
    ax.bar(range(len(rows)), [r for _, r, _ in rows], color="#2ca02c")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([f"{lbl}\n(n={n})" for lbl, _, n in rows], fontsize=7)
    ax.set(ylabel="goal reached", ylim=(0, 1), title="closed loop")
    return _save(fig, path)
