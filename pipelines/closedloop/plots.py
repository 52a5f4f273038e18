"""The paper's figures as PNG: cumulative coral visible along the trajectory (gc vs direct),
sample trajectories over a top view of the world, and a spliced mission over the logged
trajectories it was cut from. Matplotlib with the Agg backend (no display)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipelines.closedloop.episode import EpisodeResult  # noqa: E402
from pipelines.closedloop.missions import Mission, Trajectory  # noqa: E402

__all__ = ["plot_coral_cumulative", "plot_mission", "plot_trajectories"]

_COLOURS = {"gc": "tab:purple", "direct": "tab:orange", "bc": "tab:green", "gc_clip": "tab:blue"}


def _cumulative(r: EpisodeResult, grid: np.ndarray) -> np.ndarray:
    c = np.nan_to_num(np.asarray(r.trace["coral"], dtype=np.float64))
    c[0] = 0.0
    cum = np.cumsum(c)
    s = np.linspace(0.0, 1.0, len(cum))
    out: np.ndarray = np.interp(grid, s, cum)
    return out


def plot_coral_cumulative(results: dict[str, list[EpisodeResult]], path: str | Path) -> Path:
    """Mean (and interquartile band) of the cumulative coral visible against the fraction of
    the trajectory travelled, one curve per policy, over all its episodes."""
    grid = np.linspace(0.0, 1.0, 101)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for name, rs in results.items():
        if not rs:
            continue
        m = np.array([_cumulative(r, grid) for r in rs])
        col = _COLOURS.get(name)
        ax.plot(grid, m.mean(axis=0), color=col, label=f"{name} (n={len(rs)})")
        lo, hi = np.percentile(m, [25, 75], axis=0)
        ax.fill_between(grid, lo, hi, color=col, alpha=0.2)
    ax.set_xlabel("fraction of trajectory")
    ax.set_ylabel("cumulative coral visible (sum of per-step fractions)")
    ax.set_title("Cumulative coral visible, start to goal")
    ax.legend()
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _top(ax: Any, world: Any) -> None:
    img = world.top_view(600)[..., ::-1]  # BGR -> RGB, north up
    ax.imshow(img, extent=(0, world.size, 0, world.size), origin="upper")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def plot_trajectories(
    world: Any, results: dict[str, list[EpisodeResult]], path: str | Path, n: int = 4
) -> Path:
    """The first ``n`` episodes of each policy over the world's top view (coral purple, sand
    beige, rock grey), with starts (o) and goals (x)."""
    fig, ax = plt.subplots(figsize=(7, 7), dpi=120)
    _top(ax, world)
    for name, rs in results.items():
        for k, r in enumerate(rs[:n]):
            ax.plot(r.trace["x"], r.trace["y"], color=_COLOURS.get(name), lw=1.5,
                    label=name if k == 0 else None)  # fmt: skip
            ax.plot(*r.mission.start_xy, "o", color="white", ms=5, mec="k")
            wp = np.asarray(r.mission.waypoints)
            ax.plot(wp[:, 0], wp[:, 1], "x", color="red", ms=7)
    pts = np.vstack(
        [np.column_stack([r.trace["x"], r.trace["y"]]) for rs in results.values() for r in rs[:n]]
    )
    lo, hi = pts.min(axis=0) - 8, pts.max(axis=0) + 8
    ax.set_xlim(max(0, lo[0]), min(world.size, hi[0]))
    ax.set_ylim(max(0, lo[1]), min(world.size, hi[1]))
    ax.legend(loc="upper right")
    ax.set_title("Sample trajectories: " + " vs ".join(results))
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_mission(
    world: Any,
    trajectories: list[Trajectory],
    mission: Mission,
    result: EpisodeResult | None,
    path: str | Path,
) -> Path:
    """The logged trajectories (the ensemble a mission is spliced from), one spliced mission's
    waypoints and, when given, the path a policy flew through them."""
    fig, ax = plt.subplots(figsize=(7, 7), dpi=120)
    _top(ax, world)
    for t in trajectories:
        ax.plot(t.xy[:, 0], t.xy[:, 1], color="k", lw=0.6, alpha=0.5)
    wp = np.asarray(mission.waypoints)
    ax.plot(wp[:, 0], wp[:, 1], "-x", color="red", ms=8, label="spliced waypoints")
    ax.plot(*mission.start_xy, "o", color="white", mec="k", ms=6)
    if result is not None:
        ax.plot(result.trace["x"], result.trace["y"], color=_COLOURS["gc"], lw=1.5,
                label=f"flown ({result.waypoints_reached}/{result.n_waypoints})")  # fmt: skip
    ax.legend(loc="upper right")
    ax.set_title("Spliced mission over the exploration trajectories")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
