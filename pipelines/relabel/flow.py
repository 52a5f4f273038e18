"""The relabel stage's I/O shell: read ``frames``/``actions``/``poses``, write ``samples``,
``goals``, ``splits`` and their statistics (``_meta/stats/*``). The only module here that
touches the lake."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from pipelines.relabel.collisions import collision_times_ns
from pipelines.relabel.config import RelabelConfig
from pipelines.relabel.errors import RelabelError
from pipelines.relabel.labels import read_labels
from pipelines.relabel.sampler import GoalSampler
from pipelines.relabel.samples import SampleReport, build_samples
from pipelines.relabel.splits import assign_splits
from pipelines.relabel.stats import goals_stats, samples_stats
from pipelines.version import PIPELINE_VERSION, code_version
from storage import Lake, LakeError

__all__ = ["RelabelSummary", "run_relabel"]

_POSE_COLS = ("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz", "sigma_x", "sigma_y")


@dataclass(frozen=True)
class RelabelSummary:
    """What one relabel run wrote."""

    lake: str
    logs: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]  # (log_id, reason)
    n_samples: int
    n_segments: int
    n_goals: int
    n_negative: int
    n_labelled: int
    labels_unmatched: int
    split_id: str
    split_counts: dict[str, int]  # split -> segments
    config_hash: str
    reports: tuple[SampleReport, ...]
    seconds: float


def _read_log(lake: Lake, log_id: str, config: RelabelConfig) -> tuple[pl.DataFrame, ...]:
    j = config.join
    frames = (
        lake.scan("frames", log_id)
        .filter(pl.col("camera") == j.camera)
        .select("t_ns", "frame_idx")
        .collect()
    )
    actions = (
        lake.scan("actions", log_id).select("t_ns", "yaw_class", "pitch_class", "source").collect()
        if lake.has("actions", log_id)
        else pl.DataFrame(
            schema={
                "t_ns": pl.Int64,
                "yaw_class": pl.Int8,
                "pitch_class": pl.Int8,
                "source": pl.String,
            }
        )
    )
    poses = (
        lake.scan("poses", log_id)
        .filter(pl.col("kind") == j.pose_kind)
        .select(_POSE_COLS)
        .collect()
    )
    return frames, actions, poses


def run_relabel(lake_root: str | Path, *, config: RelabelConfig) -> RelabelSummary:
    """Build ``samples``, ``goals`` and ``splits`` for the lake's logs, with statistics.

    Logs are those with front frames (or ``config.log_ids``); a log without poses of the
    configured kind is skipped and reported. Deterministic: the same lake and config give
    byte-identical ``samples`` and ``goals`` partitions. Raises :class:`RelabelError` when a
    named log is missing or no log yields samples.
    """
    t0 = time.perf_counter()
    lake = Lake(lake_root)
    labels = read_labels(config.labels) if config.labels is not None else None
    frame_logs = lake.keys("frames")
    if config.log_ids is not None:
        absent = sorted(set(config.log_ids) - set(frame_logs))
        if absent:
            raise RelabelError(f"{lake.root}: log(s) {absent} have no frames partition")
        logs = sorted(set(config.log_ids))
    else:
        logs = frame_logs
    pose_logs = set(lake.keys("poses"))
    skipped: list[tuple[str, str]] = []
    samples: dict[str, pl.DataFrame] = {}
    goals: dict[str, pl.DataFrame] = {}
    reports: list[SampleReport] = []
    for log_id in logs:
        if log_id not in pose_logs:
            skipped.append((log_id, "no poses partition (run odometry first)"))
            continue
        frames, actions, poses = _read_log(lake, log_id, config)
        if frames.height == 0:
            skipped.append((log_id, f"no frames of camera {config.join.camera!r}"))
            continue
        if poses.height == 0:
            skipped.append((log_id, f"no poses of kind {config.join.pose_kind!r}"))
            continue
        log_labels = labels.filter(pl.col("log_id") == log_id) if labels is not None else None
        coll = (
            collision_times_ns(lake, log_id, config.join.collision_kinds)
            if max(config.join.collision_cut_s) > 0
            else None
        )
        s, rep = build_samples(log_id, frames, actions, poses, config.join, log_labels, coll)
        reports.append(rep)
        sampler = GoalSampler(
            s,
            tau=config.tau,
            seed=config.seed,
            k=config.k,
            negative_fraction=config.negative_fraction,
            include_low_quality=config.include_low_quality,
        )
        samples[log_id] = s
        goals[log_id] = sampler.frame(epoch=0)
    if not samples or all(s.height == 0 for s in samples.values()):
        why = "; ".join(f"{lg}: {r}" for lg, r in skipped) or "every log lost all its frames"
        raise RelabelError(f"{lake.root}: no samples to relabel ({why})")

    all_samples = pl.concat(list(samples.values()))
    all_goals = pl.concat(list(goals.values()))
    split_id, split_table = assign_splits(
        all_samples.select("log_id", "segment_id"),
        by=config.split_by,
        val_fraction=config.val_fraction,
        seed=config.seed,
    )
    try:
        with lake.transaction() as tx:
            for log_id in samples:
                tx.write("samples", log_id, samples[log_id])
                tx.write("goals", log_id, goals[log_id])
            tx.write("splits", split_id, split_table)
    except LakeError as e:
        raise RelabelError(f"{lake.root}: writing samples/goals failed: {e}") from None

    n_unmatched = sum(r.labels_unmatched for r in reports)
    if labels is not None:
        n_unmatched += labels.filter(~pl.col("log_id").is_in(list(samples))).height
    split_counts = {
        str(k): int(v) for k, v in split_table.group_by("split").len().sort("split").iter_rows()
    }
    run_info: dict[str, Any] = {
        "config": config.model_dump(mode="json"),
        "config_hash": config.config_hash(),
        "goal_format": config.goal_format,
        "split_id": split_id,
        "pipeline_version": PIPELINE_VERSION,
        "code_version": code_version("relabel"),
        "logs": sorted(samples),
    }
    lake.write_meta("stats/samples", {**samples_stats(all_samples), **run_info})
    lake.write_meta("stats/goals", {**goals_stats(all_goals), **run_info})
    lake.write_meta(
        "stats/splits", {"split_id": split_id, "by": config.split_by, "segments": split_counts}
    )
    return RelabelSummary(
        lake=str(lake.root),
        logs=tuple(sorted(samples)),
        skipped=tuple(skipped),
        n_samples=all_samples.height,
        n_segments=sum(r.n_segments for r in reports),
        n_goals=all_goals.height,
        n_negative=int(all_goals["negative"].sum()),
        n_labelled=sum(r.n_labelled for r in reports),
        labels_unmatched=n_unmatched,
        split_id=split_id,
        split_counts=split_counts,
        config_hash=config.config_hash(),
        reports=tuple(reports),
        seconds=time.perf_counter() - t0,
    )
