"""Uncertainty-guided exploration, exactly as the paper's section of that name.

Pure maths (:func:`entropy`, :func:`gate_weight`, :func:`mix`) and a wrapper,
:class:`ExploringPolicy`, around any :class:`pipelines.policy.Policy`. Time advances by one
control period per ``predict`` call (the wrapper is called once per control step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines.closedloop.config import ExplorationConfig
from pipelines.policy import N_CLASSES, Policy, one_hot

__all__ = ["ExplorationStep", "ExploringPolicy", "entropy", "gate_weight", "mix"]


def _dist(p: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(p, dtype=np.float64).reshape(-1)
    if q.shape != (N_CLASSES,) or not np.isfinite(q).all() or np.any(q < 0) or q.sum() <= 0:
        raise ValueError(f"{name} must be 7 finite non-negative numbers with a positive sum")
    out: np.ndarray = q / q.sum()
    return out


def entropy(p: np.ndarray) -> float:
    """Shannon entropy of a categorical distribution, nats (0 log 0 = 0); in [0, ln 7]."""
    q = _dist(p, "p")
    nz = q[q > 0]
    return float(-(nz * np.log(nz)).sum())


def gate_weight(h_nats: float, bandwidth_nats: float) -> float:
    """The paper's gate ``w_H = 1 - exp(-0.5 (H / B)^2)``: 0 when certain, towards 1 when not."""
    if bandwidth_nats <= 0:
        raise ValueError(f"bandwidth_nats must be positive, got {bandwidth_nats}")
    return float(1.0 - np.exp(-0.5 * (h_nats / bandwidth_nats) ** 2))


def mix(f: np.ndarray, f_expl: np.ndarray, w: float) -> np.ndarray:
    """``f_hat = (1 - w) f + w f_expl`` (a distribution when both are, for w in [0, 1])."""
    if not 0.0 <= w <= 1.0:
        raise ValueError(f"w must lie in [0, 1], got {w}")
    out: np.ndarray = (1.0 - w) * _dist(f, "f") + w * _dist(f_expl, "f_expl")
    return out


@dataclass(frozen=True)
class ExplorationStep:
    """What the wrapper did at one control step (for logs and tests)."""

    t_s: float
    expl_class: int
    entropy_nats: float
    weight: float
    resampled: bool
    source: str = "policy"


class ExploringPolicy:
    """A policy whose yaw distribution is mixed with a held exploration action.

    Pitch passes through unchanged (the paper explores yaw). ``reset(seed)`` restarts time
    and the seeded generator; the same seed and inputs give the same outputs. With
    ``config.draw == "branch"`` each step says whether the exploration action was taken
    (:attr:`last_source`, and ``source`` in :attr:`history`).
    """

    def __init__(self, policy: Policy, config: ExplorationConfig, control_hz: float) -> None:
        if control_hz <= 0:
            raise ValueError(f"control_hz must be positive, got {control_hz}")
        self.policy = policy
        self.config = config
        self.dt_s = 1.0 / control_hz
        self.p_expl = np.asarray(config.p_expl, dtype=np.float64)
        self.history: list[ExplorationStep] = []
        self.reset(config.seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart at t = 0 with a fresh generator (seed defaults to the config's)."""
        self._rng = np.random.default_rng(self.config.seed if seed is None else seed)
        self._t = 0.0
        self._until = -1.0  # resample at the first step
        self._cls = 0
        self.history = []
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def _resample(self) -> None:
        self._cls = int(self._rng.choice(N_CLASSES, p=self.p_expl)) - 3
        hold = float(self._rng.uniform(self.config.t_lo_s, self.config.t_hi_s))
        self._until = self._t + hold

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The wrapped policy's distributions with the yaw mixed as the paper's equation."""
        yaw, pitch = self.policy.predict(image, goal)
        resampled = self._t >= self._until
        if resampled:
            self._resample()
        h = entropy(yaw)
        w = gate_weight(h, self.config.bandwidth_nats)
        source = "policy"
        if self.config.draw == "branch":
            explore = bool(self._rng.random() < w)
            f_hat = one_hot(self._cls) if explore else _dist(yaw, "yaw_probs")
            source = "exploration" if explore else "policy"
        else:
            f_hat = mix(yaw, one_hot(self._cls), w)
        self.history.append(ExplorationStep(self._t, self._cls, h, w, resampled, source))
        self._t += self.dt_s
        return f_hat, _dist(pitch, "pitch_probs")

    @property
    def last_source(self) -> str:
        """The action source of the last step: 'exploration' or 'policy'."""
        return self.history[-1].source if self.history else "policy"
