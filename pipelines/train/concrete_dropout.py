"""Concrete Dropout (Gal, Hron and Kendall 2017): a dropout rate learned by gradient descent.

The Bernoulli mask is relaxed to a concrete distribution with temperature t:
``z = sigmoid((log p - log(1-p) + log u - log(1-u)) / t)``, ``u ~ U(0, 1)``, and the input is
multiplied by ``(1 - z) / (1 - p)``. The regulariser of one layer (its KL term) is

    l^2 / N * ||W||^2 / (1 - p)  +  2 K / N * (p log p + (1 - p) log (1 - p))

with N the number of training examples, K the layer's input dimension and l a prior
length-scale; the training loss adds it weighted by lambda_1.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["ConcreteDropout", "concrete_regulariser"]

_EPS = 1e-7


class ConcreteDropout(nn.Module):
    """Concrete dropout on the input of a linear ``layer`` (the mask is always sampled: MC)."""

    def __init__(self, layer: nn.Linear, *, init_p: float = 0.1, temperature: float = 0.1) -> None:
        super().__init__()
        self.layer = layer
        self.temperature = temperature
        self.p_logit = nn.Parameter(torch.tensor(math.log(init_p) - math.log(1 - init_p)))

    @property
    def p(self) -> Tensor:
        """The dropout probability, sigmoid of the learned logit."""
        return torch.sigmoid(self.p_logit)

    def forward(self, x: Tensor, u: Tensor | None = None) -> Tensor:
        """Drop inputs with the concrete mask drawn from ``u`` (uniform noise shaped like x;
        drawn with torch's global generator when None), then apply the layer."""
        if u is None:
            u = torch.rand_like(x)
        p = self.p
        logit = (
            torch.log(p + _EPS)
            - torch.log(1 - p + _EPS)
            + torch.log(u + _EPS)
            - torch.log(1 - u + _EPS)
        )
        drop = torch.sigmoid(logit / self.temperature)
        out: Tensor = self.layer(x * (1 - drop) / (1 - p))
        return out

    def regulariser(self, *, n_train: int, length_scale: float) -> Tensor:
        """This layer's Concrete Dropout regulariser (see the module docstring)."""
        return concrete_regulariser(
            self.p,
            sum_sq_weights=sum((w * w).sum() for w in self.layer.parameters()),  # type: ignore[arg-type]
            input_dim=self.layer.in_features,
            n_train=n_train,
            length_scale=length_scale,
        )


def concrete_regulariser(
    p: Tensor, *, sum_sq_weights: Tensor, input_dim: int, n_train: int, length_scale: float
) -> Tensor:
    """``l^2/N ||W||^2/(1-p) + 2K/N (p log p + (1-p) log(1-p))`` (weights include biases)."""
    weight_reg = length_scale**2 / n_train * sum_sq_weights / (1 - p)
    neg_entropy = p * torch.log(p) + (1 - p) * torch.log(1 - p)
    return weight_reg + 2.0 * input_dim / n_train * neg_entropy
