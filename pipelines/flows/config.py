"""The pipeline config: a training preset plus per-stage overrides, validated by each stage.

Flow parameters stay JSON (so a served deployment can carry them); the stage config objects
are built from them here, and their canonical JSON is hashed into the cache keys.
"""

from __future__ import annotations

import importlib
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from pipelines.configs import validate
from pipelines.flows.errors import ConfigError

__all__ = ["PipelineConfig", "Preset", "load_pipeline_config"]

Preset = Literal["tiny", "demo", "paper"]

#: relabel's required fields get these defaults (tau: the paper's 30 control steps)
_RELABEL_DEFAULTS: dict[str, Any] = {"tau": 30, "seed": 0}


def _build(stage: str, module: str, cls: str, fields: dict[str, Any]) -> Any:
    model = getattr(importlib.import_module(module), cls)
    return validate(model, fields, f"config [{stage}]", ConfigError)


class PipelineConfig(BaseModel):
    """Preset and overrides of every stage (each a table of that stage's config fields)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    preset: Preset = Field("demo", description="training preset: tiny | demo | paper")
    ingest: dict[str, Any] = Field(default_factory=dict)
    odometry: dict[str, Any] = Field(default_factory=dict)
    relabel: dict[str, Any] = Field(default_factory=dict)
    train: dict[str, Any] = Field(default_factory=dict)
    evaluate: dict[str, Any] = Field(default_factory=dict)

    def ingest_config(self) -> Any:
        return _build("ingest", "pipelines.ingest.config", "IngestConfig", self.ingest)

    def odometry_config(self) -> Any:
        return _build("odometry", "pipelines.odometry.config", "OdometryConfig", self.odometry)

    def relabel_config(self) -> Any:
        fields = {**_RELABEL_DEFAULTS, **self.relabel}
        return _build("relabel", "pipelines.relabel.config", "RelabelConfig", fields)

    def train_config(self) -> Any:
        mod = importlib.import_module("pipelines.train.config")
        try:
            return mod.preset(self.preset, **self.train)
        except Exception as e:  # the train package's ConfigError names the field
            raise ConfigError(f"config [train]: {e}") from None

    def evaluate_config(self) -> dict[str, Any]:
        return dict(self.evaluate)


def load_pipeline_config(
    path: str | Path | None = None, *, preset: str | None = None
) -> PipelineConfig:
    """A config from a TOML file (``preset = ...`` and tables ``[ingest]``, ``[train]``, ...)."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as e:
            raise ConfigError(f"{p}: cannot read config: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: invalid TOML: {e}") from None
    if preset is not None:
        data["preset"] = preset
    return validate(PipelineConfig, data, "config", ConfigError)
