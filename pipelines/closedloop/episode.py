"""Run one episode of a policy in an environment and keep every step (pure of the lake).

The policy sees the front image and the active waypoint in the body frame; classes are the
rounded expected class of its distributions, their argmax, or a sample from a generator seeded
by the episode's seed (``pipelines.policy.classes_from_probs``); with the rule ``mode`` the yaw
is the expected class of its likeliest mode alone (:func:`mode_class`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipelines.closedloop.env import NavEnv
from pipelines.closedloop.errors import PolicyError
from pipelines.closedloop.missions import Mission
from pipelines.closedloop.policies import reset_policy
from pipelines.policy import ACTION_CLASSES, N_CLASSES, Policy, classes_from_probs

__all__ = ["EpisodeResult", "mode_class", "run_episode"]


def mode_class(probs: np.ndarray, halfwidth: int = 1) -> int:
    """The rounded expected class of the likeliest mode of a distribution over ``-3..3``: the
    argmax class (the first where several tie) and its ``halfwidth`` neighbours on each side,
    renormalised. A unimodal distribution gives about its rounded mean; a bimodal one the
    mean of its larger peak, so that two intentions (turn hard to the goal, hold the course
    over coral) are not averaged into a turn that serves neither."""
    q = np.asarray(probs, dtype=np.float64).reshape(-1)
    if q.shape != (N_CLASSES,) or not np.all(np.isfinite(q)) or np.any(q < 0) or q.sum() <= 0:
        raise ValueError(f"probs must be 7 finite non-negative numbers summing above 0, got {q!r}")
    i = int(np.argmax(q))
    lo, hi = max(0, i - halfwidth), min(N_CLASSES, i + halfwidth + 1)
    w = q[lo:hi]
    return int(np.clip(np.rint(float(w @ ACTION_CLASSES[lo:hi]) / float(w.sum())), -3, 3))


@dataclass
class EpisodeResult:
    """An episode's summary and its per-step trace (world metres, seconds, fractions)."""

    mission: Mission
    seed: int
    reached: bool
    waypoints_reached: int
    n_waypoints: int
    collisions: int
    time_s: float
    path_m: float
    coral_visible: float
    out_of_support: int
    end_reason: str
    trace: dict[str, list[float]] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "mission": self.mission.name,
            "seed": self.seed,
            "start_x": self.mission.start_xy[0],
            "start_y": self.mission.start_xy[1],
            "start_yaw": self.mission.start_yaw,
            "goal_x": float(self.mission.waypoints[-1][0]),
            "goal_y": float(self.mission.waypoints[-1][1]),
            "reached": self.reached,
            "waypoints_reached": self.waypoints_reached,
            "n_waypoints": self.n_waypoints,
            "collisions": self.collisions,
            "time_s": self.time_s,
            "path_m": self.path_m,
            "coral_visible": self.coral_visible,
            "out_of_support": self.out_of_support,
            "end_reason": self.end_reason,
        }

    def as_dict(self) -> dict[str, Any]:
        return {**self.summary(), "mission_detail": self.mission.as_dict(), "trace": self.trace}


def run_episode(
    env: NavEnv,
    policy: Policy,
    mission: Mission,
    *,
    seed: int,
    action: str = "mean",
    max_steps: int | None = None,
) -> EpisodeResult:
    """Drive ``policy`` through ``mission`` in ``env`` until the episode ends (classes by
    ``action``, the pitch's climbs by the env's ``EpisodeConfig.climb_tail``)."""
    reset_policy(policy, seed)
    rng = np.random.default_rng(seed) if action == "sample" else None
    climb_tail = env.config.climb_tail
    obs, info = env.reset(seed=seed, options={"mission": mission})
    keys = ("t_s", "x", "y", "z", "yaw", "coral", "dist", "wp", "yaw_class", "pitch_class")
    trace: dict[str, list[float]] = {k: [] for k in keys}

    def record(info: dict[str, Any], yc: int, pc: int) -> None:
        x, y, z, yaw, _ = info["pose"]
        c = info["coral_visible"]
        for k, v in zip(
            keys,
            (info["t_s"], x, y, z, yaw, c, info["distance_m"], info["waypoint_index"], yc, pc),
            strict=True,
        ):
            trace[k].append(float(v))

    record(info, 0, 0)
    reason = info["end_reason"]
    steps = 0
    while reason is None:
        try:
            yaw_p, pitch_p = policy.predict(obs["image"], obs["goal"].astype(np.float64))
            yc, pc = classes_from_probs(
                yaw_p, pitch_p, rng, mean=action in ("mean", "mode"), climb_tail=climb_tail
            )
            if action == "mode":
                yc = mode_class(yaw_p)
        except ValueError as e:
            raise PolicyError(f"{type(policy).__name__}: {e}") from e
        obs, _, term, trunc, info = env.step(np.array([yc + 3, pc + 3]))
        trace["yaw_class"][-1], trace["pitch_class"][-1] = float(yc), float(pc)
        record(info, 0, 0)
        reason = info["end_reason"]
        steps += 1
        if max_steps is not None and steps >= max_steps and reason is None:
            reason = "max_steps"
        assert reason is not None or not (term or trunc)
    xy = np.column_stack([trace["x"], trace["y"]])
    path = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0
    coral = np.asarray(trace["coral"], dtype=np.float64)
    n_wp = int(info["n_waypoints"])
    return EpisodeResult(
        mission=mission,
        seed=seed,
        reached=int(info["waypoints_reached"]) >= n_wp,
        waypoints_reached=int(info["waypoints_reached"]),
        n_waypoints=n_wp,
        collisions=int(reason == "collision"),
        time_s=float(info["t_s"]),
        path_m=path,
        coral_visible=float(np.nansum(coral[1:])),
        out_of_support=int(info["out_of_support"]),
        end_reason=str(reason),
        trace=trace,
    )
