"""Ingest configuration and the topic map (TOML) that says which topic is which sensor."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from pipelines.ingest.errors import TopicMapError

__all__ = ["IngestConfig", "TopicMap", "TopicSpec", "TableName", "load_topic_map"]

#: Lake tables ingest writes from messages ("skip" in a topic map ignores a topic).
TableName = Literal[
    "imu",
    "depth",
    "sonar",
    "mag",
    "frames",
    "cameras",
    "onboard_odom",
    "ground_truth",
    "actions",
    "skip",
]
AccelUnits = Literal["auto", "m/s^2", "g"]


class IngestConfig(BaseModel):
    """How logs are converted (constants SI units). Frozen; validated on construction."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    water_density_kg_m3: float = Field(
        default=1025.0, gt=0, description="rho for depth from pressure"
    )
    surface_pressure_pa: float = Field(
        default=101325.0, gt=0, description="absolute pressure at z=0"
    )
    gravity_m_s2: float = Field(default=9.80665, gt=0)
    raw_image_encoding: Literal["png", "jpeg"] = "png"
    jpeg_quality: int = Field(default=95, ge=1, le=100)
    imu_accel_units: AccelUnits = Field(
        default="auto",
        description="'auto' reads IMU acceleration as g when the median |a| of the first "
        "samples is near 1 (a warning says so), else m/s^2",
    )
    batch_rows: int = Field(
        default=8192, ge=1, description="rows buffered per table before a write"
    )
    batch_bytes: int = Field(
        default=16 << 20, ge=1 << 10, description="image bytes buffered per write"
    )
    max_record_bytes: int = Field(
        default=1 << 30,
        ge=1 << 10,
        description="largest MCAP record or chunk (uncompressed) accepted",
    )
    stamp_offset_warn_s: float = Field(
        default=60.0, gt=0, description="warn when header stamps differ from log time by more"
    )
    force: bool = Field(
        default=False, description="re-ingest a log whose bytes are already in the lake"
    )
    auto_detect: bool = Field(
        default=True, description="recognise standard types on unmapped topics"
    )


class TopicSpec(BaseModel):
    """What one topic is: its table, camera name (frames/cameras) and options."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    table: TableName
    camera: str | None = Field(default=None, description="camera name for frames/cameras")
    type: str | None = Field(default=None, description="message type for schemaless channels")
    accel_units: AccelUnits | None = None

    @field_validator("camera")
    @classmethod
    def _camera_ok(cls, v: str | None) -> str | None:
        if v is not None and (not v or "/" in v):
            raise ValueError(f"camera name {v!r} must be non-empty without '/'")
        return v


class DepthConstants(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    water_density_kg_m3: float | None = Field(default=None, gt=0)
    surface_pressure_pa: float | None = Field(default=None, gt=0)


class TopicMap(BaseModel):
    """Topic -> sensor table map, plus depth constants. ``auto=false`` disables type guessing."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    topics: dict[str, TopicSpec] = Field(default_factory=dict)
    depth: DepthConstants = Field(default_factory=DepthConstants)
    auto: bool = True

    def apply(self, config: IngestConfig) -> IngestConfig:
        """The config with this map's depth constants and auto flag applied."""
        upd: dict[str, object] = {"auto_detect": config.auto_detect and self.auto}
        if self.depth.water_density_kg_m3 is not None:
            upd["water_density_kg_m3"] = self.depth.water_density_kg_m3
        if self.depth.surface_pressure_pa is not None:
            upd["surface_pressure_pa"] = self.depth.surface_pressure_pa
        return config.model_copy(update=upd)


def load_topic_map(path: str | Path) -> TopicMap:
    """Read a topic map TOML file; :class:`TopicMapError` names the file and the bad field."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise TopicMapError(f"topic map {p}: cannot read: {e}") from None
    try:
        return TopicMap.model_validate(data)
    except ValidationError as e:
        errs = "; ".join(
            f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()
        )
        raise TopicMapError(f"topic map {p}: {errs}") from None
