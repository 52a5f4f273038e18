"""Training configuration: pydantic models, the `tiny`/`demo`/`paper` presets and TOML overrides.

Every field is validated on construction; errors name the field. The resolved config is saved
as ``config.json`` in the run directory and hashed into the run id.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipelines.configs import deep_merge, validate
from pipelines.train.errors import ConfigError

__all__ = [
    "ModelConfig",
    "DataConfig",
    "AugmentConfig",
    "OptimConfig",
    "EvalConfig",
    "InitConfig",
    "TrainConfig",
    "PRESETS",
    "preset",
    "load_config",
    "config_hash",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ModelConfig(_Frozen):
    """Network: ResNet-18 backbone, Concrete Dropout heads, optional goal input."""

    kind: Literal["bc", "gc"] = "bc"
    #: channels of the first ResNet stage (64 is the standard ResNet-18; smaller for tests)
    width: int = Field(64, ge=4, le=256)
    #: hidden units of the dense layer shared by both heads
    hidden: int = Field(256, ge=4)
    goal_combine: Literal["multiply", "concat"] = "multiply"
    #: cartesian: (gx, gy) / goal_scale_m; polar: (g_range / goal_scale_m, g_bearing rad)
    goal_format: Literal["cartesian", "polar"] = "cartesian"
    goal_scale_m: float = Field(10.0, gt=0)
    #: initial Concrete Dropout probability of every dropout layer
    init_p: float = Field(0.1, gt=0, lt=1)
    #: temperature of the concrete (relaxed Bernoulli) distribution
    temperature: float = Field(0.1, gt=0)
    #: prior length-scale l of Concrete Dropout's weight regulariser (l^2 / N)
    length_scale: float = Field(1e-2, ge=0)


class DataConfig(_Frozen):
    """What is read from the lake and how images are prepared."""

    image_height: int = Field(96, ge=16)
    image_width: int = Field(128, ge=16)
    #: split to use from the `splits` table; None: the only one there, or a seeded split by
    #: segment made here when the table is empty
    split_id: str | None = None
    val_fraction: float = Field(0.2, gt=0, lt=1)
    split_seed: int = 0
    #: gc goals: 'resample' draws fresh goals every epoch with relabel's sample_goals,
    #: 'table' uses the materialised `goals` table, 'auto' resample when available
    goal_source: Literal["auto", "resample", "table"] = "auto"
    tau: int = Field(30, ge=1)
    negative_fraction: float = Field(0.0, ge=0, lt=1)
    #: gc: samples whose `quality_ok` is false (bad localisation) neither get nor serve as
    #: goals (null counts as ok); bc uses every sample, its labels need no pose
    require_quality_ok: bool = True
    #: keep decoded, resized images in memory after their first use
    cache_images: bool = True
    num_workers: int = Field(0, ge=0)
    #: use at most this many training samples (first by log and time); None: all
    max_samples: int | None = Field(None, ge=1)


class AugmentConfig(_Frozen):
    """Seeded image augmentations for underwater images (each a function of seed, epoch, item)."""

    enabled: bool = True
    #: brightness gain drawn from [1 - b, 1 + b]
    brightness: float = Field(0.2, ge=0, lt=1)
    #: per-channel (B, G, R) gain drawn from [1 - c, 1 + c] (colour cast of water)
    colour_cast: float = Field(0.1, ge=0, lt=1)
    blur_prob: float = Field(0.2, ge=0, le=1)
    #: Gaussian blur sigma drawn from [0.3, blur_sigma_max] pixels
    blur_sigma_max: float = Field(1.2, gt=0.3)
    #: mirror left-right with probability 0.5, negating the yaw class and the goal's y
    hflip: bool = False


class OptimConfig(_Frozen):
    """Optimiser and loss weights (the paper's lambda_1, lambda_2 and label smoothing)."""

    epochs: int = Field(30, ge=1)
    batch_size: int = Field(32, ge=1)
    lr: float = Field(1e-3, gt=0)
    weight_decay: float = Field(0.0, ge=0)
    #: learning rate over the run's optimiser steps: 'constant' (``lr`` throughout) or
    #: 'cosine', ``lr (f + (1 - f) (1 + cos(pi s / S)) / 2)`` at step s of S = epochs x
    #: batches per epoch, f = ``lr_min_fraction`` (schedule.lr_at; a function of the step
    #: alone, so a resumed run goes on where it stopped)
    lr_schedule: Literal["constant", "cosine"] = "constant"
    lr_min_fraction: float = Field(0.0, ge=0, le=1)
    label_smoothing: float = Field(0.1, ge=0, lt=1)
    #: weight of the Concrete Dropout regulariser L_reg
    lambda_1: float = Field(1.0, ge=0)
    #: weight of the negative-entropy (confidence) penalty
    lambda_2: float = Field(0.1, ge=0)
    #: weigh each example by its class's training frequency ** -class_balance, per head
    #: (loss.class_weights): 0 is the paper's plain loss; 1 gives every class equal total
    #: weight, so the rare turns and pitch-ups that avoid a coral head are not drowned out by
    #: "straight on"
    class_balance: float = Field(0.0, ge=0, le=1)
    #: which epoch's weights become the run's model (``model.safetensors``): the lowest
    #: validation loss (NLL of the MC-mean predictions, both heads), the highest validation
    #: accuracy (mean of yaw and pitch), or the last epoch; the last stays in the checkpoint
    select: Literal["val_loss", "val_acc", "last"] = "val_loss"
    #: early stopping: end the run once the `select` metric has not improved for this many
    #: epochs (None: train all epochs); needs a `select` other than 'last'
    patience: int | None = Field(None, ge=1)

    @model_validator(mode="after")
    def _check_patience(self) -> OptimConfig:
        if self.patience is not None and self.select == "last":
            raise ValueError("patience needs select 'val_loss' or 'val_acc', not 'last'")
        return self


class EvalConfig(_Frozen):
    """Offline evaluation and inference."""

    mc_samples: int = Field(20, ge=1)
    ece_bins: int = Field(10, ge=2)
    #: exponential smoothing of the policy's distributions: s = a p + (1 - a) s_prev
    smoothing_alpha: float = Field(0.5, gt=0, le=1)


class InitConfig(_Frozen):
    """Where the weights start: fresh (``run`` None) or from another run's selected weights.

    A gc started from a bc is the paper's bc "extended" with the goal: the bc's backbone,
    trunk and heads, the goal layer neutral (warm_start.py). The source's weights' SHA-256
    enters the run id, so the id names what the run started from.
    """

    #: run directory whose ``model.safetensors`` starts this run; None: fresh weights
    run: str | None = None
    #: hold the started backbone fixed (weights and batch-norm statistics); needs ``run``
    freeze_backbone: bool = False

    @model_validator(mode="after")
    def _check(self) -> InitConfig:
        if self.freeze_backbone and self.run is None:
            raise ValueError("freeze_backbone needs run (a backbone to hold)")
        return self


class TrainConfig(_Frozen):
    """The whole training config; `preset` names the preset it started from."""

    preset: str = "paper"
    seed: int = 0
    #: torch intra-op threads (fixed: results are bit-identical only for the same count)
    threads: int = Field(2, ge=1)
    model: ModelConfig = ModelConfig.model_validate({})
    data: DataConfig = DataConfig.model_validate({})
    augment: AugmentConfig = AugmentConfig.model_validate({})
    optim: OptimConfig = OptimConfig.model_validate({})
    eval: EvalConfig = EvalConfig.model_validate({})
    init: InitConfig = InitConfig.model_validate({})

    def with_overrides(self, **changes: Any) -> TrainConfig:
        """A copy with nested changes, e.g. ``with_overrides(model={'kind': 'gc'}, seed=3)``."""
        return _validate(deep_merge(self.model_dump(), changes), "overrides")


def _validate(d: dict[str, Any], source: str) -> TrainConfig:
    return validate(TrainConfig, d, source, ConfigError)


_PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {
        "threads": 1,
        "model": {"width": 8, "hidden": 32},
        "data": {"image_height": 32, "image_width": 48},
        "optim": {"epochs": 3, "batch_size": 16, "lr": 1e-2},
        "eval": {"mc_samples": 8},
    },
    "demo": {
        "threads": 2,
        "model": {"width": 32, "hidden": 128},
        "data": {"image_height": 64, "image_width": 96},
        "optim": {"epochs": 6, "batch_size": 32, "lr": 1e-3},
    },
    "paper": {
        "threads": 2,
        "model": {"width": 64, "hidden": 256},
        "data": {"image_height": 96, "image_width": 128},
        "optim": {"epochs": 30, "batch_size": 32, "lr": 1e-3},
    },
}
PRESETS: tuple[str, ...] = tuple(_PRESETS)


def preset(name: str, **overrides: Any) -> TrainConfig:
    """The named preset (tiny: ~1 min on a CPU, for tests; demo: minutes; paper: hours)."""
    if name not in _PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return _validate(deep_merge({**_PRESETS[name], "preset": name}, overrides), f"preset {name}")


def load_config(path: str | Path | None = None, *, preset_name: str | None = None) -> TrainConfig:
    """A preset (``preset = "..."`` in the file, else `preset_name`, else paper) with the
    TOML file's tables (``[model]``, ``[data]``, ...) merged over it."""
    over: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            over = tomllib.loads(p.read_text())
        except OSError as e:
            raise ConfigError(f"{p}: cannot read config: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: invalid TOML: {e}") from None
    name = str(over.pop("preset", preset_name or "paper"))
    if name not in _PRESETS:
        raise ConfigError(f"{path}: field 'preset': unknown preset {name!r}")
    return _validate(deep_merge({**_PRESETS[name], "preset": name}, over), str(path or name))


def config_hash(config: TrainConfig) -> str:
    """SHA-256 (hex) of the config's canonical JSON."""
    blob = json.dumps(config.model_dump(mode="json"), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()
