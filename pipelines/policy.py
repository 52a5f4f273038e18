"""The policy protocol shared by the simulator, training and closed-loop evaluation.

A policy maps the front camera image (and optionally a planar goal in the body frame) to two
categorical distributions over the 7 action classes ``-3..3`` (yaw, then pitch). Only numpy.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["ACTION_CLASSES", "N_CLASSES", "Policy", "classes_from_probs", "one_hot"]

#: The action classes, index ``i`` of a distribution is class ``ACTION_CLASSES[i]``.
ACTION_CLASSES: np.ndarray = np.arange(-3, 4, dtype=np.int8)
N_CLASSES = 7


@runtime_checkable
class Policy(Protocol):
    """Anything that turns an image (and an optional goal) into yaw and pitch distributions."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Front image ``HxWx3`` uint8 BGR (as ``cv2.imdecode`` returns) and an optional planar
        goal ``(gx, gy)`` in metres in the body frame (x forward, y left) ->
        ``(yaw_probs[7], pitch_probs[7])`` over classes ``-3..3``."""
        ...


def one_hot(cls: int) -> np.ndarray:
    """A distribution putting all mass on class ``cls`` (in ``-3..3``)."""
    if not -3 <= int(cls) <= 3:
        raise ValueError(f"action class {cls} is outside -3..3")
    p = np.zeros(N_CLASSES, dtype=np.float64)
    p[int(cls) + 3] = 1.0
    return p


def classes_from_probs(
    yaw_probs: np.ndarray,
    pitch_probs: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    mean: bool = False,
    climb_tail: float | None = None,
) -> tuple[int, int]:
    """Turn two distributions over ``-3..3`` into classes: argmax, a sample when ``rng`` is
    given (seeded by the caller, so runs stay deterministic), or with ``mean`` the expected
    class rounded (a command proportional to the distribution's mean: a pitch-up that is
    likely but never the single most likely class still moves the robot).

    ``climb_tail``: the pitch class is at least the highest climb ``c > 0`` whose upper tail
    ``P(pitch >= c)`` reaches it (a climb 40 % likely at +3 is taken, not averaged to +1: a
    climb too timid meets the terrain, one too keen only loses a little altitude)."""
    out: list[int] = []
    for name, p in (("yaw_probs", yaw_probs), ("pitch_probs", pitch_probs)):
        q = np.asarray(p, dtype=np.float64).reshape(-1)
        if q.shape != (N_CLASSES,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ValueError(f"{name} must be 7 finite non-negative numbers, got {q!r}")
        s = q.sum()
        if s <= 0:
            raise ValueError(f"{name} sums to {s}, expected a positive total")
        q = q / s
        if mean:
            c = int(np.clip(np.rint(float(q @ ACTION_CLASSES)), -3, 3))
        else:
            c = (int(np.argmax(q)) if rng is None else int(rng.choice(N_CLASSES, p=q))) - 3
        if climb_tail is not None and name == "pitch_probs":
            tail = np.cumsum(q[::-1])[::-1]  # tail[i] = P(class >= i - 3)
            up = [i - 3 for i in range(4, N_CLASSES) if tail[i] >= climb_tail]
            c = max(c, up[-1]) if up else c
        out.append(c)
    return out[0], out[1]
