"""Monte Carlo inference: one backbone pass, N dropout samples of the heads, the mean
distributions and their entropy; and the policy object (the `Policy` protocol).

Dropout stays on at inference (the paper): batch norm uses its running statistics, the
Concrete Dropout masks are sampled. The policy smooths its distributions over time with an
exponential filter ``s_t = a p_t + (1 - a) s_{t-1}`` to damp oscillating commands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from pipelines.train.data import decode_image, fit_image, to_tensor
from pipelines.train.errors import PolicyError
from pipelines.train.metrics import entropy
from pipelines.train.model import PolicyNet

__all__ = ["MCPrediction", "mc_predict", "TemporalSmoother", "MCPolicy"]


@dataclass(frozen=True)
class MCPrediction:
    """Mean distributions (B, 7) over classes -3..3 and their entropies (B,) in nats."""

    yaw: np.ndarray
    pitch: np.ndarray
    yaw_entropy: np.ndarray
    pitch_entropy: np.ndarray


@torch.no_grad()
def mc_predict(
    model: PolicyNet,
    images: Tensor,
    goals: Tensor | None,
    *,
    n_samples: int,
    generator: torch.Generator | None = None,
) -> MCPrediction:
    """Mean over ``n_samples`` dropout samples (one shared backbone pass) of the softmaxes."""
    was = model.training
    model.eval()
    try:
        z = model.features(images, goals)
        noise = model.draw_noise(images.shape[0], n_samples, generator)
        yl, pl_ = model.heads(z, n_samples, noise)
        y = torch.softmax(yl.double(), -1).mean(0).numpy()
        p = torch.softmax(pl_.double(), -1).mean(0).numpy()
    finally:
        model.train(was)
    return MCPrediction(y, p, entropy(y), entropy(p))


class TemporalSmoother:
    """Exponential smoothing of a stream of distributions (``alpha`` = 1: no smoothing)."""

    def __init__(self, alpha: float) -> None:
        if not 0 < alpha <= 1:
            raise PolicyError(f"smoothing alpha must be in (0, 1], got {alpha}")
        self.alpha = alpha
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        self.state = None

    def __call__(self, p: np.ndarray) -> np.ndarray:
        self.state = (
            p.copy() if self.state is None else self.alpha * p + (1 - self.alpha) * self.state
        )
        out: np.ndarray = self.state / self.state.sum(axis=-1, keepdims=True)
        return out


class MCPolicy:
    """A trained network as a `pipelines.policy.Policy`: image (+ goal) -> yaw, pitch probs.

    Seeded (``seed``): the same sequence of calls gives the same outputs. ``smoothing_alpha``
    1.0 switches temporal smoothing off; :meth:`reset` starts a new episode.
    """

    def __init__(
        self,
        model: PolicyNet,
        *,
        image_height: int,
        image_width: int,
        n_samples: int = 20,
        smoothing_alpha: float = 1.0,
        seed: int = 0,
    ) -> None:
        self.model = model.eval()
        self.h, self.w = image_height, image_width
        self.n_samples = n_samples
        self.kind = model.kind
        self._seed = seed
        self._gen = torch.Generator().manual_seed(seed)
        self._yaw = TemporalSmoother(smoothing_alpha)
        self._pitch = TemporalSmoother(smoothing_alpha)
        self.last: MCPrediction | None = None

    def reset(self) -> None:
        """Forget the smoothing state and restart the dropout noise stream."""
        self._yaw.reset()
        self._pitch.reset()
        self._gen = torch.Generator().manual_seed(self._seed)

    def _inputs(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[Tensor, Tensor | None]:
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise PolicyError(f"image must be HxWx3 uint8 BGR, got {img.shape} {img.dtype}")
        x = to_tensor(fit_image(img, self.h, self.w)).unsqueeze(0)  # resized as training data
        if self.kind != "gc":
            return x, None
        if goal is None:
            raise PolicyError("goal-conditioned policy needs a goal (gx, gy) metres, got None")
        g = np.asarray(goal, np.float32).reshape(-1)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise PolicyError(f"goal must be 2 finite numbers (gx, gy) metres, got {goal!r}")
        return x, torch.from_numpy(g).unsqueeze(0)

    def predict_raw(self, image: np.ndarray, goal: np.ndarray | None) -> MCPrediction:
        """Unsmoothed MC prediction for one image (kept as :attr:`last`)."""
        x, g = self._inputs(image, goal)
        self.last = mc_predict(self.model, x, g, n_samples=self.n_samples, generator=self._gen)
        return self.last

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``(yaw_probs[7], pitch_probs[7])`` float64 over classes -3..3, smoothed in time."""
        r = self.predict_raw(image, goal)
        return self._yaw(r.yaw[0]), self._pitch(r.pitch[0])

    def predict_jpeg(self, data: bytes, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` on encoded image bytes (decoded like training data)."""
        return self.predict(decode_image(data, self.h, self.w), goal)
