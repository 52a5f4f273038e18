"""Start a training from another run's weights: the paper's bc "extended" to a gc.

A gc started from a bc copies the bc's backbone, trunk and heads; its goal layer starts as the
identity of the combination (multiply: weight 0, bias 1; concat: the trunk's goal columns 0),
so the untrained gc is exactly the bc for every goal and training adds the goal from there.
"""

from __future__ import annotations

from pathlib import Path

import torch

from pipelines.train.errors import CheckpointError, ConfigError
from pipelines.train.model import PolicyNet

__all__ = ["warm_start", "freeze_backbone", "init_weights_sha256"]


def init_weights_sha256(run_dir: str | Path) -> str:
    """SHA-256 (hex) of the run's selected weights (``model.safetensors``)."""
    from pipelines.train.run import _sha256

    path = Path(run_dir) / "model.safetensors"
    try:
        return _sha256(path)
    except OSError as e:
        raise ConfigError(f"init.run: {path}: {e.strerror}; is it a finished run?") from None


def warm_start(model: PolicyNet, run_dir: str | Path) -> None:
    """Copy the run's weights into ``model`` (in place); what the run lacks starts neutral.

    The source must have the same backbone width and hidden units (its image size may
    differ: the backbone pools globally). A bc starts a bc or a gc; a gc starts a gc of the
    same goal combination. A gc source for a bc is refused (its trunk reads the goal).
    """
    from pipelines.train.run import load_model

    try:
        src, _ = load_model(run_dir)
    except CheckpointError as e:
        raise ConfigError(f"init.run: {e}") from None
    if src.kind == "gc" and model.kind == "bc":
        raise ConfigError(f"init.run: {run_dir} is a gc run; a bc cannot start from it")
    if src.kind == "gc" and src.combine_mode != model.combine_mode:
        raise ConfigError(
            f"init.run: {run_dir} combines the goal by {src.combine_mode}, this run by "
            f"{model.combine_mode}"
        )
    if src.backbone.out_features != model.backbone.out_features or src.hidden != model.hidden:
        raise ConfigError(
            f"init.run: {run_dir} has width/hidden {src.backbone.out_features}/{src.hidden}, "
            f"this run {model.backbone.out_features}/{model.hidden}"
        )
    state = model.state_dict()  # the model's own tensors: the copies below go in place
    with torch.no_grad():
        for k, v in src.state_dict().items():
            if k not in state:
                continue
            if k == "trunk.layer.weight" and v.shape != state[k].shape:
                # bc -> concat gc: the image columns from the bc, the goal's start at zero
                state[k].zero_()
                state[k][:, : v.shape[1]] = v
            elif v.shape == state[k].shape:
                state[k].copy_(v)
            else:
                raise ConfigError(f"init.run: {run_dir}: {k} is {tuple(v.shape)}, "
                                  f"this run's {tuple(state[k].shape)}")  # fmt: skip
        if model.goal_fc is not None and src.goal_fc is None and model.combine_mode == "multiply":
            model.goal_fc.weight.zero_()
            model.goal_fc.bias.fill_(1.0)


def freeze_backbone(model: PolicyNet) -> None:
    """Hold the backbone's weights; the caller keeps it in eval mode (batch-norm statistics
    held too) after every ``model.train()``."""
    for p in model.backbone.parameters():
        p.requires_grad_(False)
    model.backbone.eval()
