"""The paper's training loss for one head, summed over yaw and pitch, plus lambda_1 L_reg.

Per example and head, with smoothed one-hot labels q = (1 - e) onehot + e / 7 and the
predicted distribution f:  ``-sum_j q_j log f_j + lambda_2 sum_j f_j log f_j``. The second
term is lambda_2 times the negative entropy of f, which penalises over-confident predictions
as the paper's text says (its equation prints the sign of the entropy term the other way).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import ArrayLike
from torch import Tensor

__all__ = ["class_weights", "head_loss", "policy_loss", "LossParts"]


def class_weights(labels: ArrayLike, n_classes: int, balance: float) -> Tensor:
    """Per-class loss weights ``w_c`` proportional to ``freq_c ** -balance`` (0: all 1; 1: every
    class weighs as much in total), scaled so the mean weight over ``labels`` is 1. Classes
    absent from ``labels`` get the largest present weight."""
    y = np.asarray(labels, dtype=np.int64).ravel()
    freq = np.bincount(y, minlength=n_classes)[:n_classes].astype(np.float64) / max(len(y), 1)
    w = np.ones(n_classes)
    present = freq > 0
    if balance > 0 and present.any():
        w[present] = freq[present] ** -balance
        w[~present] = w[present].max()
        w /= float(np.sum(freq * w))
    return torch.tensor(w, dtype=torch.float32)


def head_loss(
    logits: Tensor, target: Tensor, *, label_smoothing: float, lambda_2: float,
    weight: Tensor | None = None,
) -> Tensor:  # fmt: skip
    """Mean over examples (and MC samples) of CE with label smoothing + lambda_2 (-entropy),
    each example weighted by ``weight[target]`` when given (:func:`class_weights`).

    ``logits`` (..., C), ``target`` class indices (...,) int64 in [0, C).
    """
    c = logits.shape[-1]
    logp = F.log_softmax(logits, dim=-1)
    q = F.one_hot(target, c).to(logp.dtype) * (1 - label_smoothing) + label_smoothing / c
    ce = -(q * logp).sum(-1)
    neg_entropy = (logp.exp() * logp).sum(-1)
    per = ce + lambda_2 * neg_entropy
    if weight is not None:
        per = per * weight.to(per.dtype)[target]
    return per.mean()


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
    weights: tuple[Tensor, Tensor] | None = None,
) -> LossParts:
    """``l(yaw) + l(pitch) + lambda_1 * reg``; logits (S, B, 7), targets (B,); ``weights``:
    per-class weights of the yaw and pitch heads (:func:`class_weights`), or None."""
    s = yaw_logits.shape[0]
    yt = yaw_target.unsqueeze(0).expand(s, -1)
    pt = pitch_target.unsqueeze(0).expand(s, -1)
    wy, wp = weights if weights is not None else (None, None)
    ls, l2 = label_smoothing, lambda_2
    pred = head_loss(yaw_logits, yt, label_smoothing=ls, lambda_2=l2, weight=wy) + head_loss(
        pitch_logits, pt, label_smoothing=ls, lambda_2=l2, weight=wp
    )
    return LossParts(pred + lambda_1 * reg, pred, reg)
