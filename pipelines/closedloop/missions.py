"""Missions: a start pose and a sequence of waypoints (world metres, x east, y north).

- :func:`random_goal_missions`: the paper's randomised start/goal pairs (one waypoint).
- :func:`splice_missions`: waypoint sequences walked along logged trajectories and spliced
  where two trajectories meet with compatible headings, so the robot has flown every leg
  (the paper's "Waypoint Selection and Controller" section).
- :func:`random_missions`: waypoints in random directions, for contrast (often unrealisable
  with a constant forward speed).

All take a seeded generator's seed; the same seed gives the same missions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from pipelines.closedloop.config import MissionConfig
from pipelines.closedloop.errors import MissionError

__all__ = [
    "Bounds",
    "Mission",
    "Trajectory",
    "random_goal_missions",
    "random_missions",
    "splice_missions",
    "wrap_angle",
]


def wrap_angle(a: np.ndarray | float) -> Any:
    """Angle(s) wrapped to (-pi, pi] (radians)."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


@dataclass(frozen=True)
class Bounds:
    """An axis-aligned rectangle of the world, metres."""

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float

    def shrink(self, m: float) -> Bounds:
        b = Bounds(self.x_lo + m, self.x_hi - m, self.y_lo + m, self.y_hi - m)
        if b.x_lo >= b.x_hi or b.y_lo >= b.y_hi:
            raise MissionError(f"a margin of {m} m leaves no room inside {self}")
        return b

    def contains(self, xy: np.ndarray) -> np.ndarray:
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out: np.ndarray = (
            (p[:, 0] >= self.x_lo) & (p[:, 0] <= self.x_hi)
            & (p[:, 1] >= self.y_lo) & (p[:, 1] <= self.y_hi)
        )  # fmt: skip
        return out


@dataclass(frozen=True)
class Trajectory:
    """A logged trajectory: planar positions (n, 2) m and headings (n,) rad, world frame."""

    xy: np.ndarray
    yaw: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        if self.xy.ndim != 2 or self.xy.shape[1] != 2 or len(self.yaw) != len(self.xy):
            raise MissionError(f"trajectory {self.name!r}: xy must be (n, 2) with n headings")

    @property
    def arc(self) -> np.ndarray:
        """Cumulative path length along the trajectory, metres (0 at the first point)."""
        d = np.linalg.norm(np.diff(self.xy, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(d)])


@dataclass(frozen=True)
class Mission:
    """A start pose (x, y, yaw; optional z) and waypoints (k, 2), world metres/radians."""

    name: str
    kind: str
    start_xy: tuple[float, float]
    start_yaw: float
    waypoints: np.ndarray
    start_z: float | None = None
    sources: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) == 0:
            raise MissionError(f"mission {self.name!r}: waypoints must be (k >= 1, 2)")

    @property
    def length_m(self) -> float:
        """Straight-line length start -> wp0 -> ... -> wp(k-1), metres."""
        pts = np.vstack([np.asarray(self.start_xy)[None], self.waypoints])
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "start_xy": list(self.start_xy),
            "start_yaw": self.start_yaw,
            "start_z": self.start_z,
            "waypoints": np.asarray(self.waypoints).tolist(),
            "sources": list(self.sources),
        }


def random_goal_missions(n: int, bounds: Bounds, config: MissionConfig, seed: int) -> list[Mission]:
    """``n`` random start poses (uniform position and heading inside ``bounds`` less the
    margin) with one goal each at a uniform range in ``goal_range_m`` and uniform bearing."""
    inner = bounds.shrink(config.margin_m)
    rng = np.random.default_rng(seed)
    out: list[Mission] = []
    lo, hi = config.goal_range_m
    for i in range(n):
        for _ in range(10_000):
            s = np.array([rng.uniform(inner.x_lo, inner.x_hi), rng.uniform(inner.y_lo, inner.y_hi)])
            yaw = float(rng.uniform(-np.pi, np.pi))
            r, b = rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)
            g = s + r * np.array([np.cos(b), np.sin(b)])
            if inner.contains(g)[0]:
                break
        else:
            raise MissionError(f"no goal {lo}-{hi} m away fits inside {inner}")
        out.append(Mission(f"pair-{i:03d}", "pair", (float(s[0]), float(s[1])), yaw, g[None]))
    return out


def random_missions(n: int, bounds: Bounds, config: MissionConfig, seed: int) -> list[Mission]:
    """``n`` missions of ``n_waypoints`` waypoints, each leg a uniform length in
    ``random_leg_m`` in a uniform random direction (rejected if it leaves the bounds)."""
    inner = bounds.shrink(config.margin_m)
    rng = np.random.default_rng(seed)
    lo, hi = config.random_leg_m
    out: list[Mission] = []
    for i in range(n):
        s = np.array([rng.uniform(inner.x_lo, inner.x_hi), rng.uniform(inner.y_lo, inner.y_hi)])
        yaw = float(rng.uniform(-np.pi, np.pi))
        pts: list[np.ndarray] = []
        cur = s
        while len(pts) < config.n_waypoints:
            b, r = rng.uniform(-np.pi, np.pi), rng.uniform(lo, hi)
            nxt = cur + r * np.array([np.cos(b), np.sin(b)])
            if inner.contains(nxt)[0]:
                pts.append(nxt)
                cur = nxt
        out.append(
            Mission(f"random-{i:03d}", "random", (float(s[0]), float(s[1])), yaw, np.array(pts))
        )
    return out


def _walk(
    trajs: list[Trajectory],
    tree: cKDTree,
    owner: np.ndarray,
    local: np.ndarray,
    config: MissionConfig,
    bounds: Bounds | None,
    rng: np.random.Generator,
) -> tuple[list[np.ndarray], tuple[int, int], list[str]] | None:
    arcs = [t.arc for t in trajs]
    ti = int(rng.integers(len(trajs)))
    if arcs[ti][-1] < config.spacing_m:
        return None
    i = int(
        rng.integers(0, max(1, int(np.searchsorted(arcs[ti], arcs[ti][-1] - config.spacing_m))))
    )
    start = (ti, i)
    wps: list[np.ndarray] = []
    used = [trajs[ti].name]
    since = 0.0
    max_heading = np.deg2rad(config.splice_heading_deg)
    for _ in range(100_000):
        t, a = trajs[ti], arcs[ti]
        if i + 1 < len(t.xy):
            since += a[i + 1] - a[i]
            i += 1
            if since >= config.spacing_m:
                p = t.xy[i]
                if bounds is not None and not bounds.contains(p)[0]:
                    return None
                wps.append(p.copy())
                since = 0.0
                if len(wps) == config.n_waypoints:
                    return wps, start, used
            # splice now and then, and always at a trajectory's end
            if i + 1 < len(t.xy) and rng.random() > 0.02:
                continue
        p, h = t.xy[i], t.yaw[i]
        cand = np.asarray(tree.query_ball_point(p, config.splice_radius_m), dtype=np.int64)
        if cand.size:
            tj, lj = owner[cand], local[cand]
            hdg = np.array([trajs[a_].yaw[b_] for a_, b_ in zip(tj, lj, strict=True)])
            rem = np.array([arcs[a_][-1] - arcs[a_][b_] for a_, b_ in zip(tj, lj, strict=True)])
            ok = (tj != ti) & (np.abs(wrap_angle(hdg - h)) <= max_heading)
            ok &= rem >= config.spacing_m
            cand = cand[ok]
        if cand.size == 0:
            if i + 1 < len(t.xy):
                continue
            return None
        k = int(cand[int(rng.integers(cand.size))])
        ti, i = int(owner[k]), int(local[k])
        since += float(np.hypot(*(trajs[ti].xy[i] - p)))  # the jump counts as path
        if trajs[ti].name not in used:
            used.append(trajs[ti].name)
    return None


def splice_missions(
    trajectories: list[Trajectory],
    n: int,
    config: MissionConfig,
    seed: int,
    bounds: Bounds | None = None,
    max_attempts: int = 2000,
) -> list[Mission]:
    """``n`` missions of ``n_waypoints`` waypoints spaced ``spacing_m`` along logged paths,
    spliced between trajectories that pass within ``splice_radius_m`` of each other with
    headings within ``splice_heading_deg``. The start is the logged pose where the walk began.
    Raises :class:`MissionError` when the trajectories cannot supply a mission."""
    trajs = [t for t in trajectories if len(t.xy) >= 2]
    if not trajs:
        raise MissionError("no trajectory with at least 2 poses to splice missions from")
    inner = bounds.shrink(config.margin_m) if bounds is not None else None
    owner = np.concatenate([np.full(len(t.xy), k, np.int64) for k, t in enumerate(trajs)])
    local = np.concatenate([np.arange(len(t.xy), dtype=np.int64) for t in trajs])
    tree = cKDTree(np.vstack([t.xy for t in trajs]))
    rng = np.random.default_rng(seed)
    out: list[Mission] = []
    for _ in range(max_attempts):
        if len(out) == n:
            break
        res = _walk(trajs, tree, owner, local, config, inner, rng)
        if res is None:
            continue
        wps, (ti, i), used = res
        s = trajs[ti].xy[i]
        if inner is not None and not inner.contains(s)[0]:
            continue
        out.append(
            Mission(
                f"spliced-{len(out):03d}", "spliced", (float(s[0]), float(s[1])),
                float(trajs[ti].yaw[i]), np.array(wps), sources=tuple(used),
            )
        )  # fmt: skip
    if len(out) < n:
        total = sum(float(t.arc[-1]) for t in trajs)
        raise MissionError(
            f"only {len(out)} of {n} spliced missions of {config.n_waypoints} waypoints "
            f"{config.spacing_m} m apart from {len(trajs)} trajectories ({total:.0f} m of path)"
        )
    return out
