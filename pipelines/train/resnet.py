"""ResNet-18 (He et al. 2016) written here: torchvision is not available beside CPU torch.

Batch norm layers synchronise their statistics across processes under torch.distributed, so
that DDP training with a global batch B matches one process with batch B.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ResNet18", "BatchNorm2d", "BasicBlock"]


class BatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are over the global batch of all DDP processes.

    With one process (or in eval) it is exactly ``nn.BatchNorm2d``. On CPU/gloo, where
    ``nn.SyncBatchNorm`` is unavailable, sums are all-reduced with the differentiable
    ``torch.distributed.nn.all_reduce``.
    """

    def forward(self, x: Tensor) -> Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized()):
            return super().forward(x)
        if dist.get_world_size() == 1:
            return super().forward(x)
        import torch.distributed.nn as dnn

        n_local = x.shape[0] * x.shape[2] * x.shape[3]
        s = torch.cat(
            [x.sum(dim=(0, 2, 3)), (x * x).sum(dim=(0, 2, 3)), x.new_tensor([float(n_local)])]
        )
        s = dnn.all_reduce(s)  # type: ignore[no-untyped-call]
        c = x.shape[1]
        n = s[-1]
        mean = s[:c] / n
        var = s[c : 2 * c] / n - mean * mean
        with torch.no_grad():
            m = self.momentum if self.momentum is not None else 0.1
            assert self.running_mean is not None and self.running_var is not None
            self.running_mean.mul_(1 - m).add_(m * mean.detach())
            self.running_var.mul_(1 - m).add_(m * var.detach() * n / (n - 1))
            if self.num_batches_tracked is not None:
                self.num_batches_tracked.add_(1)
        y = (x - mean[None, :, None, None]) / torch.sqrt(var[None, :, None, None] + self.eps)
        out: Tensor = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return out


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (a 1x1 projection when shapes change)."""

    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = BatchNorm2d(cout)
        self.down: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), BatchNorm2d(cout)
            )

    def forward(self, x: Tensor) -> Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + self.down(x))


class ResNet18(nn.Module):
    """ResNet-18 feature extractor: image (B, 3, H, W) -> pooled features (B, 8 * width).

    ``width`` is the first stage's channel count (64 in the standard network).
    """

    def __init__(self, width: int = 64) -> None:
        super().__init__()
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(3, w, 7, 2, 3, bias=False), BatchNorm2d(w), nn.ReLU(), nn.MaxPool2d(3, 2, 1)
        )
        chans = [w, 2 * w, 4 * w, 8 * w]
        layers: list[nn.Module] = []
        cin = w
        for i, c in enumerate(chans):
            stride = 1 if i == 0 else 2
            layers += [BasicBlock(cin, c, stride), BasicBlock(c, c, 1)]
            cin = c
        self.layers = nn.Sequential(*layers)
        self.out_features = 8 * w
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        # zero-init the last BN of each block (Goyal et al.): blocks start as identities
        for m in self.modules():
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = torch.flatten(F.adaptive_avg_pool2d(self.layers(self.stem(x)), 1), 1)
        return out
