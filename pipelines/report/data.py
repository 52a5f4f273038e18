"""The report's only lake reader: per-log time series and per-run metrics, as numpy arrays.

Image tables are read by their ``t_ns`` and ``camera`` columns alone (projection pushdown),
never their bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from pipelines.report.stats import F64, I64
from storage import Lake

__all__ = ["LogData", "RunData", "read_log", "read_logs", "read_runs", "read_closed_loop"]

#: sensor streams shown per log: (label, table, camera or None)
SENSORS: tuple[tuple[str, str, str | None], ...] = (
    ("imu", "imu", None),
    ("depth", "depth", None),
    ("sonar", "sonar", None),
    ("mag", "mag", None),
    ("front camera", "frames", "front"),
    ("down camera", "frames", "down"),
    ("actions", "actions", None),
    ("onboard odom", "onboard_odom", None),
    ("ground truth", "ground_truth", None),
)


@dataclass
class LogData:
    """What the report shows of one log."""

    log_id: str
    row: dict[str, Any]
    sensors: dict[str, I64] = field(default_factory=dict)
    vo_t: I64 | None = None
    vo_tracked: np.ndarray | None = None
    vo_inliers: F64 | None = None
    poses_t: I64 | None = None
    poses_xyz: F64 | None = None
    poses_vo_ok: np.ndarray | None = None
    gt_t: I64 | None = None
    gt_xyz: F64 | None = None
    odom_xyz: F64 | None = None


@dataclass
class RunData:
    """One row of the ``runs`` table with its metrics decoded."""

    run_id: str
    kind: str
    row: dict[str, Any]
    metrics: dict[str, Any]


def _t(df: pl.DataFrame) -> I64:
    return df["t_ns"].to_numpy().astype(np.int64)


def _xyz(df: pl.DataFrame) -> F64:
    return df.select("x", "y", "z").to_numpy().astype(np.float64)


def read_log(lake: Lake, log_id: str, row: dict[str, Any]) -> LogData:
    """Sensor timestamps, VO keyframes, smoothed poses and ground truth of one log."""
    d = LogData(log_id, row)
    for label, table, camera in SENSORS:
        if not lake.has(table, log_id):
            continue
        lf = lake.scan(table, log_id)
        if camera is not None:
            lf = lf.filter(pl.col("camera") == camera)
        t = lf.select("t_ns").collect()
        if t.height:
            d.sensors[label] = _t(t)
    if lake.has("vo", log_id):
        vo = lake.scan("vo", log_id).select("t_ns", "tracked", "n_inliers").collect()
        d.vo_t, d.vo_tracked = _t(vo), vo["tracked"].fill_null(False).to_numpy()
        d.vo_inliers = vo["n_inliers"].fill_null(0).to_numpy().astype(np.float64)
    if lake.has("poses", log_id):
        ps = lake.scan("poses", log_id).select("t_ns", "x", "y", "z", "vo_ok", "kind").collect()
        kinds = set(ps["kind"].drop_nulls().to_list())
        if "rate" in kinds:
            ps = ps.filter(pl.col("kind") == "rate")
        elif "frame" in kinds:
            ps = ps.filter(pl.col("kind") == "frame")
        ps = ps.sort("t_ns")
        d.poses_t, d.poses_xyz = _t(ps), _xyz(ps)
        d.poses_vo_ok = ps["vo_ok"].fill_null(True).to_numpy()
    if lake.has("ground_truth", log_id):
        gt = lake.scan("ground_truth", log_id).select("t_ns", "x", "y", "z").collect().sort("t_ns")
        d.gt_t, d.gt_xyz = _t(gt), _xyz(gt)
    if lake.has("onboard_odom", log_id):
        od = lake.scan("onboard_odom", log_id).select("t_ns", "x", "y", "z").collect().sort("t_ns")
        d.odom_xyz = _xyz(od)
    return d


def read_logs(lake: Lake, *, max_logs: int = 50) -> list[LogData]:
    """The newest ``max_logs`` logs of the ``logs`` table, oldest first."""
    if not lake.has("logs"):
        return []
    logs = lake.read("logs").sort("ingested_at", nulls_last=False).tail(max_logs)
    return [read_log(lake, str(r["log_id"]), r) for r in logs.iter_rows(named=True)]


def _metrics(raw: Any) -> dict[str, Any]:
    if not raw:
        return {}
    try:
        m = json.loads(raw)
    except (TypeError, ValueError):
        return {}
    return m if isinstance(m, dict) else {}


def read_runs(lake: Lake, *, max_runs: int = 20) -> list[RunData]:
    """The newest ``max_runs`` rows of ``runs``, oldest first."""
    if not lake.has("runs"):
        return []
    runs = lake.read("runs").sort("finished_at", nulls_last=False).tail(max_runs)
    return [
        RunData(str(r["run_id"]), str(r["kind"]), r, _metrics(r["metrics"]))
        for r in runs.iter_rows(named=True)
    ]


def read_closed_loop(lake: Lake) -> pl.DataFrame:
    """Every closed-loop episode (the ``closed_loop`` table), possibly empty."""
    return lake.read("closed_loop") if lake.has("closed_loop") else pl.DataFrame()
