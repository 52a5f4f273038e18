"""Configuration of the relabel stage (validated, frozen, hashable into cache keys)."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["RelabelConfig", "JoinConfig"]


class JoinConfig(BaseModel):
    """How front frames, actions and poses are joined by time and cut into segments.

    Times are int64 nanoseconds. A gap longer than ``max_gap_ns`` between consecutive
    timestamps of frames, actions (logged or labelled) or poses ends a segment.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    camera: str = Field(
        default="front", min_length=1, description="camera whose frames are samples"
    )
    action_strategy: Literal["nearest", "backward", "forward"] = Field(
        default="nearest", description="as-of join strategy of actions onto frame times"
    )
    action_tolerance_ns: int = Field(
        default=100_000_000, ge=0, description="max |frame - action| ns"
    )
    pose_kind: Literal["frame", "rate"] = Field(
        default="frame", description="poses.kind rows to use"
    )
    pose_tolerance_ns: int = Field(default=5_000_000, ge=0, description="max |frame - pose| ns")
    label_tolerance_ns: int = Field(
        default=1_000_000, ge=0, description="max |frame - label t_ns| ns"
    )
    #: the heads a label overrides: both (a human label file), or one, the other kept as
    #: logged (a frame without a logged action then makes no sample)
    label_heads: tuple[Literal["yaw", "pitch"], ...] = Field(default=("yaw", "pitch"), min_length=1)
    max_gap_ns: int = Field(default=500_000_000, gt=0, description="a longer gap ends a segment")
    max_sigma_xy_m: float = Field(
        default=1.0, gt=0, description="samples with sigma_xy above this (m) are quality_ok = false"
    )
    missing_sigma_ok: bool = Field(
        default=True, description="quality_ok where the pose has no sigma (null); false to reject"
    )
    #: (before, after) seconds: the frames from ``before`` ahead of each logged collision of
    #: ``collision_kinds`` to ``after`` past it are dropped and their segment split there (the
    #: simulator logs its collisions, relabel/collisions.py): the actions that flew into the
    #: reef teach no policy, and no hindsight goal is drawn across a contact. (0, 0): keep all
    collision_cut_s: tuple[float, float] = Field(default=(0.0, 0.0))
    collision_kinds: tuple[str, ...] = Field(default=("terrain",), min_length=1)

    @field_validator("label_heads")
    @classmethod
    def _heads_once(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(v)) != len(v):
            raise ValueError(f"a head named twice in {list(v)}")
        return v

    @field_validator("collision_cut_s")
    @classmethod
    def _cut_non_negative(cls, v: tuple[float, float]) -> tuple[float, float]:
        if min(v) < 0:
            raise ValueError("collision_cut_s must be two non-negative seconds (before, after)")
        return v


class RelabelConfig(BaseModel):
    """Everything that determines the ``samples``, ``goals`` and ``splits`` tables."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    tau: int = Field(..., ge=1, description="max goal step offset (steps of the control rate)")
    seed: int = Field(..., ge=0, description="seed of goals and split")
    k: int = Field(default=1, ge=1, le=1024, description="goals per sample in the goals table")
    goal_format: Literal["cartesian", "polar"] = Field(
        default="cartesian", description="preferred goal input for training (both are stored)"
    )
    negative_fraction: float = Field(default=0.0, ge=0.0, lt=1.0, description="share of negatives")
    include_low_quality: bool = Field(
        default=False, description="sample goals also from/to samples with quality_ok = false"
    )
    labels: Path | None = Field(default=None, description="human label file (CSV or Parquet)")
    split_by: Literal["log", "segment"] = Field(default="log", description="unit of the split")
    val_fraction: float = Field(
        default=0.2, ge=0.0, lt=1.0, description="share of validation units"
    )
    log_ids: tuple[str, ...] | None = Field(
        default=None, description="logs to relabel (default all)"
    )
    join: JoinConfig = Field(default_factory=JoinConfig)

    @field_validator("labels")
    @classmethod
    def _labels_exist(cls, v: Path | None) -> Path | None:
        if v is not None and not Path(v).is_file():
            raise ValueError("no such label file")
        return v

    def config_hash(self) -> str:
        """SHA-256 (16 hex) of the JSON of this config (label file by content)."""
        h = hashlib.sha256(self.model_dump_json(exclude={"labels"}).encode())
        if self.labels is not None:
            h.update(Path(self.labels).read_bytes())
        return h.hexdigest()[:16]
