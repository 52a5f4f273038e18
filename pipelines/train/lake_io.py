"""The train stage's only lake access: read samples, frames, goals and splits; write `runs`."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipelines.train.config import DataConfig
from pipelines.train.errors import DataError
from storage import Lake

__all__ = ["SampleSet", "LakeData", "read_lake_data", "write_run_row"]

_SORT = ["log_id", "segment_id", "step", "t_ns"]


@dataclass(frozen=True, eq=False)
class SampleSet:
    """Samples of one split with their JPEG bytes, sorted by (log_id, segment_id, step).

    ``frame`` holds the ``samples`` columns (quality_ok nulls filled with true); ``jpeg[i]``
    is row i's front-camera image as stored (JPEG or PNG bytes). ``goals`` (for gc, from the
    materialised table) has ``row`` (index into this set), ``gx, gy`` metres body frame and
    ``negative``; None when not read.
    """

    frame: pl.DataFrame
    jpeg: list[bytes]
    goals: pl.DataFrame | None = None

    def __len__(self) -> int:
        return self.frame.height

    @property
    def yaw_idx(self) -> np.ndarray:
        return (self.frame["yaw_class"].to_numpy().astype(np.int64)) + 3

    @property
    def pitch_idx(self) -> np.ndarray:
        return (self.frame["pitch_class"].to_numpy().astype(np.int64)) + 3


@dataclass(frozen=True, eq=False)
class LakeData:
    train: SampleSet
    val: SampleSet
    split_id: str
    split_source: str
    #: SHA-256 over the content hashes of the tables read (samples, frames, splits, goals)
    data_hash: str
    table_hashes: dict[str, str] = field(default_factory=dict)


def _split_table(
    lake: Lake, samples: pl.DataFrame, cfg: DataConfig
) -> tuple[str, pl.DataFrame, str]:
    ids = lake.keys("splits")
    if cfg.split_id is not None:
        if cfg.split_id not in ids:
            raise DataError(
                f"{lake.root}: split {cfg.split_id!r} not in table 'splits' (has: {ids or 'none'})"
            )
        sid = cfg.split_id
    elif len(ids) == 1:
        sid = ids[0]
    elif len(ids) > 1:
        raise DataError(
            f"{lake.root}: table 'splits' has {len(ids)} splits {ids}; name one with data.split_id"
        )
    else:
        from pipelines.relabel.splits import assign_splits

        sid, table = assign_splits(
            samples.select("log_id", "segment_id"),
            by="segment",
            val_fraction=cfg.val_fraction,
            seed=cfg.split_seed,
        )
        return sid, table.select("log_id", "segment_id", "split"), "made here by segment"
    table = lake.read("splits", sid).select("log_id", "segment_id", "split")
    bad = sorted(set(table["split"].unique().to_list()) - {"train", "val"})
    if bad:
        raise DataError(f"{lake.root}: splits/{sid}: unknown split value(s) {bad}")
    return sid, table, f"table splits/{sid}"


def _frames(lake: Lake, logs: list[str]) -> pl.DataFrame:
    return (
        lake.scan("frames", logs)
        .filter(pl.col("camera") == "front")
        .select("log_id", "frame_idx", "image")
        .collect()
    )


def _attach_images(lake: Lake, s: pl.DataFrame, frames: pl.DataFrame) -> list[bytes]:
    j = s.select("log_id", "frame_idx").join(
        frames, on=["log_id", "frame_idx"], how="left", maintain_order="left"
    )
    if j.height != s.height:
        raise DataError(
            f"{lake.root}: table 'frames' has duplicate front frames (log_id, frame_idx)"
        )
    missing = j.filter(pl.col("image").is_null())
    if missing.height:
        r = missing.row(0, named=True)
        raise DataError(
            f"{lake.root}: {missing.height} sample(s) have no front frame in table 'frames' "
            f"(first: log {r['log_id']}, frame_idx {r['frame_idx']})"
        )
    return j["image"].to_list()


def _goal_rows(s: pl.DataFrame, goals: pl.DataFrame) -> pl.DataFrame:
    idx = s.select("log_id", "t_ns").with_row_index("row")
    return (
        goals.join(idx, on=["log_id", "t_ns"], how="inner")
        .sort("row", "k")
        .select(pl.col("row").cast(pl.Int64), "gx", "gy", pl.col("negative").fill_null(False))
    )


def read_lake_data(
    lake_root: str | Path, cfg: DataConfig, *, kind: str, read_goals: bool
) -> LakeData:
    """Read what a run needs: train/val samples with images (and materialised goals)."""
    lake = Lake(lake_root)
    logs = lake.keys("samples")
    if not logs:
        raise DataError(f"{lake.root}: table 'samples' is empty (run relabel first)")
    samples = lake.read("samples", logs).with_columns(pl.col("quality_ok").fill_null(True))
    for c in ("yaw_class", "pitch_class", "segment_id"):
        if samples[c].null_count():
            raise DataError(f"{lake.root}: table 'samples' has nulls in column {c!r}")
    bad = samples.filter((pl.col("yaw_class").abs() > 3) | (pl.col("pitch_class").abs() > 3))
    if bad.height:
        r = bad.row(0, named=True)
        raise DataError(f"{lake.root}: samples of log {r['log_id']}: action class outside -3..3")
    if samples["step"].null_count():
        samples = samples.with_columns(
            pl.col("t_ns").rank("ordinal").over("log_id", "segment_id").cast(pl.Int32).alias("step")
        )
    sid, split, source = _split_table(lake, samples, cfg)
    samples = samples.join(split, on=["log_id", "segment_id"], how="left")
    unassigned = samples.filter(pl.col("split").is_null())
    if unassigned.height:
        r = unassigned.row(0, named=True)
        raise DataError(
            f"{lake.root}: split {sid}: log {r['log_id']} segment {r['segment_id']} is in no split"
        )
    samples = samples.sort(_SORT)
    train = samples.filter(pl.col("split") == "train")
    val = samples.filter(pl.col("split") == "val")
    if cfg.max_samples is not None:
        train = train.head(cfg.max_samples)
    if train.height == 0 or val.height == 0:
        raise DataError(
            f"{lake.root}: split {sid} leaves {train.height} train and {val.height} val samples"
        )
    frames = _frames(lake, logs)
    hashes = {
        "samples": lake.content_hash("samples"),
        "frames": lake.content_hash("frames", logs),
        "splits": lake.content_hash("splits", sid) if source.startswith("table") else source,
    }
    tg = vg = None
    if kind == "gc" and read_goals:
        goals = lake.read("goals", logs) if lake.keys("goals") else None
        if goals is None or goals.height == 0:
            raise DataError(f"{lake.root}: table 'goals' is empty (data.goal_source='table')")
        hashes["goals"] = lake.content_hash("goals", lake.keys("goals"))
        tg, vg = _goal_rows(train, goals), _goal_rows(val, goals)
        if tg.height == 0 or vg.height == 0:
            raise DataError(f"{lake.root}: table 'goals' has no goal for the train or val samples")
    data_hash = hashlib.sha256(json.dumps(hashes, sort_keys=True).encode()).hexdigest()
    return LakeData(
        train=SampleSet(train, _attach_images(lake, train, frames), tg),
        val=SampleSet(val, _attach_images(lake, val, frames), vg),
        split_id=sid,
        split_source=source,
        data_hash=data_hash,
        table_hashes=hashes,
    )


def write_run_row(
    lake_root: str | Path,
    *,
    run_id: str,
    kind: str,
    config_hash: str,
    data_hash: str,
    seed: int,
    started_at: dt.datetime,
    finished_at: dt.datetime,
    metrics: dict[str, Any],
    artifact_uri: str,
    config_json: str,
    code_version: str,
    pipeline_version: str,
) -> None:
    """Write (replace) the `runs` partition of ``run_id``."""
    Lake(lake_root).write_partition(
        "runs",
        run_id,
        {
            "run_id": [run_id],
            "kind": [kind],
            "config_hash": [config_hash],
            "data_hash": [data_hash],
            "seed": [seed],
            "started_at": [started_at],
            "finished_at": [finished_at],
            "metrics": [json.dumps(metrics, sort_keys=True)],
            "artifact_uri": [artifact_uri],
            "pipeline_version": [pipeline_version],
            "config_json": [config_json],
            "code_version": [code_version],
        },
    )
