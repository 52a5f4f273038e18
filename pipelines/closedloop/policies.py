"""Policies behind the shared protocol (``pipelines.policy.Policy``): the greedy ``direct``
baseline, and loaders for trained ``bc`` and ``gc`` runs.

Goals are planar ``(gx, gy)`` metres in the body frame (x forward, y left); the bearing is
anticlockwise from forward, so a goal on the left gives a positive (left) yaw class.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.closedloop.config import DirectConfig
from pipelines.closedloop.errors import PolicyError
from pipelines.policy import Policy, one_hot

__all__ = [
    "BehaviourPriorPolicy",
    "DirectPolicy",
    "EnsemblePolicy",
    "GoalClipPolicy",
    "GoalFreePolicy",
    "direct_yaw_class",
    "load_trained_policy",
    "reset_policy",
]


def direct_yaw_class(goal: np.ndarray | None, gain_per_rad: float) -> int:
    """``clip(round(gain * bearing), -3, 3)`` with bearing = atan2(gy, gx) rad; 0 without goal."""
    if goal is None:
        return 0
    gx, gy = float(goal[0]), float(goal[1])
    if gx == 0.0 and gy == 0.0:
        return 0
    c = round(gain_per_rad * math.atan2(gy, gx))
    return int(max(-3, min(3, c)))


def reset_policy(policy: Policy, seed: int | None = None) -> None:
    """Start a new episode of ``policy`` where it keeps state (a ``reset`` method), passing
    ``seed`` where given and its reset takes one."""
    reset = getattr(policy, "reset", None)
    if not callable(reset):
        return
    if seed is None:
        reset()
        return
    try:
        reset(seed)
    except TypeError:
        reset()


class DirectPolicy:
    """The paper's direct baseline: turn toward the goal in proportion to its bearing, pitch 0,
    no vision (the image is ignored)."""

    def __init__(self, config: DirectConfig | None = None) -> None:
        self.config = config or DirectConfig()

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return one_hot(direct_yaw_class(goal, self.config.gain_per_rad)), one_hot(0)


class GoalFreePolicy:
    """Drops the goal before calling the wrapped policy (a ``bc`` policy ignores goals)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return self.policy.predict(image, None)

    def reset(self) -> None:
        reset_policy(self.policy)


class GoalClipPolicy:
    """Shows the wrapped (gc) policy the goal at most ``max_range_m`` away and at least
    ``min_range_m``, its direction kept (either None: no bound on that side). Above: hindsight
    goals lie at most ``tau`` control steps ahead, so a farther goal is outside what the
    policy was trained on. Below: a cartesian goal's pull on the network fades with its range,
    and a goal abeam within the turning circle the gc holds (2.9 m at yaw class 1) is circled,
    never reached; shown farther along its bearing it pulls as a goal at that range does."""

    def __init__(
        self, policy: Policy, max_range_m: float | None, min_range_m: float | None = None
    ) -> None:
        for name, v in (("clip", max_range_m), ("floor", min_range_m)):
            if v is not None and v <= 0:
                raise PolicyError(f"goal {name} range must be positive, got {v}")
        if max_range_m is not None and min_range_m is not None and min_range_m > max_range_m:
            raise PolicyError(f"goal floor {min_range_m} m is beyond the clip {max_range_m} m")
        self.policy = policy
        self.max_range_m = None if max_range_m is None else float(max_range_m)
        self.min_range_m = None if min_range_m is None else float(min_range_m)

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if goal is not None:
            g = np.asarray(goal, dtype=np.float64)
            r = float(np.hypot(g[0], g[1]))
            if self.max_range_m is not None and r > self.max_range_m:
                goal = g * (self.max_range_m / r)
            elif self.min_range_m is not None and 0.0 < r < self.min_range_m:
                goal = g * (self.min_range_m / r)
        return self.policy.predict(image, goal)

    def reset(self) -> None:
        reset_policy(self.policy)


class BehaviourPriorPolicy:
    """The gc's distributions times the behaviour policy's raised to ``weight``, renormalised
    (a product of experts; the behaviour policy, ``bc``, never sees the goal). Where bc is sure
    (a coral head ahead, coral to one side) it bends the gc's choice toward its own; where it is
    unsure (over sand) the gc's pull to the goal decides. ``heads`` names the outputs so
    combined ("yaw", "pitch"); weight 0 is the gc alone."""

    def __init__(
        self,
        policy: Policy,
        behaviour: Policy,
        weight: float,
        heads: Sequence[str] = ("yaw", "pitch"),
    ) -> None:
        if not (math.isfinite(weight) and weight >= 0):
            raise PolicyError(f"behaviour weight must be finite and >= 0, got {weight}")
        if not heads or set(heads) - {"yaw", "pitch"}:
            raise PolicyError(f"behaviour heads must be among yaw, pitch, got {list(heads)}")
        self.policy, self.behaviour, self.weight = policy, behaviour, float(weight)
        self.heads = tuple(heads)

    def _combine(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        logp = np.log(np.clip(np.asarray(p, np.float64), 1e-12, None))
        logq = np.log(np.clip(np.asarray(q, np.float64), 1e-12, None))
        z = logp + self.weight * logq
        w = np.exp(z - z.max())
        out: np.ndarray = w / w.sum()
        return out

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        yaw, pitch = self.policy.predict(image, goal)
        b_yaw, b_pitch = self.behaviour.predict(image, None)
        if "yaw" in self.heads:
            yaw = self._combine(yaw, b_yaw)
        if "pitch" in self.heads:
            pitch = self._combine(pitch, b_pitch)
        return yaw, pitch

    def reset(self) -> None:
        reset_policy(self.policy)
        reset_policy(self.behaviour)


class EnsemblePolicy:
    """The mean of several policies' distributions (an equal-weight mixture): networks trained
    alike with different seeds disagree where the data say little, and their mixture is less
    sure there than any one of them. Each member keeps its own smoothing and noise stream."""

    def __init__(self, policies: Sequence[Policy]) -> None:
        if not policies:
            raise PolicyError("an ensemble needs at least one policy")
        self.policies = list(policies)

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        outs = [p.predict(image, goal) for p in self.policies]
        yaw = np.mean([np.asarray(y, np.float64) for y, _ in outs], axis=0)
        pitch = np.mean([np.asarray(q, np.float64) for _, q in outs], axis=0)
        return yaw, pitch

    def reset(self) -> None:
        for p in self.policies:
            reset_policy(p)


def load_trained_policy(run_dir: str | Path, *, threads: int | None = 1, **options: Any) -> Policy:
    """A trained policy from a run directory, through the train stage's ``load_policy``;
    ``threads`` sets torch's intra-op threads (1: a one-image forward pass is fastest on one
    thread, and on a shared machine several times faster than on two; None: leave it).

    Imported lazily: closed-loop evaluation meets training only through its run directory.
    """
    path = Path(run_dir)
    if not path.exists():
        raise PolicyError(f"run directory {str(path)!r} does not exist")
    try:
        mod = importlib.import_module("pipelines.train")
        load = getattr(mod, "load_policy", None)
        if load is None:
            load = importlib.import_module("pipelines.train.policy").load_policy
    except (ImportError, AttributeError) as e:
        raise PolicyError(f"pipelines.train provides no load_policy ({e})") from None
    if threads is not None:
        importlib.import_module("torch").set_num_threads(int(threads))
    try:
        policy = load(path, **options)
    except Exception as e:  # translate the foreign error at the boundary
        raise PolicyError(f"{path}: cannot load policy: {e}") from e
    if not isinstance(policy, Policy):
        raise PolicyError(f"{path}: load_policy returned {type(policy).__name__}, not a Policy")
    return policy
