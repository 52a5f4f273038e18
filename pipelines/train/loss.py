"""The paper's training loss for one head, summed over yaw and pitch, plus lambda_1 L_reg.

Per example and head, with smoothed one-hot labels q = (1 - e) onehot + e / 7 and the
predicted distribution f:  ``-sum_j q_j log f_j + lambda_2 sum_j f_j log f_j``. The second
term is lambda_2 times the negative entropy of f, which penalises over-confident predictions
as the paper's text says (its equation prints the sign of the entropy term the other way).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch.nn.functional as F
from torch import Tensor

__all__ = ["head_loss", "policy_loss", "LossParts"]


def head_loss(logits: Tensor, target: Tensor, *, label_smoothing: float, lambda_2: float) -> Tensor:
    """Mean over examples (and MC samples) of CE with label smoothing + lambda_2 (-entropy).

    ``logits`` (..., C), ``target`` class indices (...,) int64 in [0, C).
    """
    c = logits.shape[-1]
    logp = F.log_softmax(logits, dim=-1)
    q = F.one_hot(target, c).to(logp.dtype) * (1 - label_smoothing) + label_smoothing / c
    ce = -(q * logp).sum(-1)
    neg_entropy = (logp.exp() * logp).sum(-1)
    return (ce + lambda_2 * neg_entropy).mean()


@dataclass(frozen=True)
class LossParts:
    total: Tensor
    pred: Tensor
    reg: Tensor


def policy_loss(
    yaw_logits: Tensor,
    pitch_logits: Tensor,
    yaw_target: Tensor,
    pitch_target: Tensor,
    reg: Tensor,
    *,
    label_smoothing: float,
    lambda_1: float,
    lambda_2: float,
) -> LossParts:
    """``l(yaw) + l(pitch) + lambda_1 * reg``; logits (S, B, 7), targets (B,)."""
    s = yaw_logits.shape[0]
    yt = yaw_target.unsqueeze(0).expand(s, -1)
    pt = pitch_target.unsqueeze(0).expand(s, -1)
    kw = {"label_smoothing": label_smoothing, "lambda_2": lambda_2}
    pred = head_loss(yaw_logits, yt, **kw) + head_loss(pitch_logits, pt, **kw)
    return LossParts(pred + lambda_1 * reg, pred, reg)
