"""The policy network: ResNet-18 features, an optional goal input, two Concrete Dropout heads.

Input images are float (B, 3, H, W) in [0, 1], channels in OpenCV's BGR order; goals are
(B, 2) metres ``(gx, gy)`` in the planar body frame (x forward, y left). Outputs are logits
(S, B, 7) for yaw and pitch over the classes -3..3 (index = class + 3), one row per Monte
Carlo sample S. All dropout sits after the backbone, so S samples cost one backbone pass.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from pipelines.train.concrete_dropout import ConcreteDropout
from pipelines.train.config import ModelConfig
from pipelines.train.resnet import ResNet18

__all__ = ["PolicyNet", "N_CLASSES", "CLASSES", "build_model"]

N_CLASSES = 7
CLASSES = tuple(range(-3, 4))


class PolicyNet(nn.Module):
    """Behaviour-cloning (``kind='bc'``) or goal-conditioned (``'gc'``) policy network."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.kind = cfg.kind
        self.combine_mode = cfg.goal_combine
        self.polar = cfg.goal_format == "polar"
        self.goal_scale_m = float(cfg.goal_scale_m)
        self.backbone = ResNet18(cfg.width)
        f = self.backbone.out_features
        d = f
        self.goal_fc: nn.Linear | None = None
        if cfg.kind == "gc":
            self.goal_fc = nn.Linear(2, f)
            d = f if cfg.goal_combine == "multiply" else 2 * f
        self.in_dim = d
        self.hidden = cfg.hidden
        kw = {"init_p": cfg.init_p, "temperature": cfg.temperature}
        self.trunk = ConcreteDropout(nn.Linear(d, cfg.hidden), **kw)
        self.yaw_head = ConcreteDropout(nn.Linear(cfg.hidden, N_CLASSES), **kw)
        self.pitch_head = ConcreteDropout(nn.Linear(cfg.hidden, N_CLASSES), **kw)
        self.register_buffer("pix_mean", torch.full((1, 3, 1, 1), 0.5))
        self.register_buffer("pix_std", torch.full((1, 3, 1, 1), 0.25))

    @property
    def dropouts(self) -> tuple[ConcreteDropout, ...]:
        return (self.trunk, self.yaw_head, self.pitch_head)

    def encode_goal(self, goal: Tensor) -> Tensor:
        """(gx, gy) metres -> the network's goal input (cartesian or polar, scaled)."""
        if self.polar:
            rng = torch.sqrt(goal[:, 0] ** 2 + goal[:, 1] ** 2) / self.goal_scale_m
            return torch.stack([rng, torch.atan2(goal[:, 1], goal[:, 0])], dim=1)
        return goal / self.goal_scale_m

    def features(self, image: Tensor, goal: Tensor | None = None) -> Tensor:
        """One backbone pass, combined with the goal embedding for gc: (B, in_dim)."""
        mean, std = self.get_buffer("pix_mean"), self.get_buffer("pix_std")
        f: Tensor = self.backbone((image - mean) / std)
        if self.goal_fc is None:
            return f
        if goal is None:
            raise ValueError("goal-conditioned model needs a goal (B, 2)")
        g: Tensor = self.goal_fc(self.encode_goal(goal))
        return f * g if self.combine_mode == "multiply" else torch.cat([f, g], dim=1)

    def noise_shapes(self, batch: int, n_samples: int = 1) -> list[tuple[int, int, int]]:
        """Shapes of the uniform noise tensors the three dropout layers consume."""
        return [
            (n_samples, batch, self.in_dim),
            (n_samples, batch, self.hidden),
            (n_samples, batch, self.hidden),
        ]

    def draw_noise(
        self, batch: int, n_samples: int = 1, generator: torch.Generator | None = None
    ) -> list[Tensor]:
        return [torch.rand(s, generator=generator) for s in self.noise_shapes(batch, n_samples)]

    def heads(
        self, z: Tensor, n_samples: int = 1, noise: list[Tensor] | None = None
    ) -> tuple[Tensor, Tensor]:
        """S Monte Carlo samples of both heads over shared features z (B, in_dim)."""
        zs = z.unsqueeze(0).expand(n_samples, -1, -1)
        u0, u1, u2 = (None, None, None) if noise is None else (noise[0], noise[1], noise[2])
        h = torch.relu(self.trunk(zs, u0))
        return self.yaw_head(h, u1), self.pitch_head(h, u2)

    def forward(
        self,
        image: Tensor,
        goal: Tensor | None = None,
        noise: list[Tensor] | None = None,
        n_samples: int = 1,
    ) -> tuple[Tensor, Tensor]:
        return self.heads(self.features(image, goal), n_samples, noise)

    def regulariser(self, *, n_train: int, length_scale: float) -> Tensor:
        """Sum of the Concrete Dropout regularisers of the three dropout layers."""
        return sum(  # type: ignore[return-value]
            d.regulariser(n_train=n_train, length_scale=length_scale) for d in self.dropouts
        )

    def dropout_p(self) -> dict[str, float]:
        """Learned dropout probabilities by layer."""
        names = ("trunk", "yaw_head", "pitch_head")
        return {n: float(d.p.detach()) for n, d in zip(names, self.dropouts, strict=True)}


def build_model(cfg: ModelConfig, seed: int) -> PolicyNet:
    """A freshly initialised network; weights depend only on (cfg, seed)."""
    state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        return PolicyNet(cfg)
    finally:
        torch.random.set_rng_state(state)
