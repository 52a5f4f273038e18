"""Checks of a lake the end-to-end flow produced (CI on sample logs; `nav2goal ci-check`).

Each check reads the lake through :mod:`storage` and says what is wrong in one line.
"""

from __future__ import annotations

import json
import math

import polars as pl

from storage import Lake

__all__ = ["check_lake"]


def _unique_log_rows(lake: Lake, problems: list[str]) -> pl.DataFrame:
    logs = lake.read("logs")
    dup = logs.group_by("log_id").len().filter(pl.col("len") > 1)
    if dup.height:
        problems.append(f"logs: duplicate log ids {dup['log_id'].to_list()}")
    bad_id = logs.filter(pl.col("sha256").str.slice(0, 16) != pl.col("log_id"))
    if bad_id.height:
        problems.append(f"logs: log_id is not sha256[:16] for {bad_id['log_id'].to_list()}")
    return logs


def check_lake(lake_root: str, *, min_logs: int = 1) -> tuple[list[str], list[str]]:
    """(problems, facts) about the lake; no problems means the lake is consistent."""
    lake = Lake(lake_root)
    problems: list[str] = []
    facts: list[str] = []
    logs = _unique_log_rows(lake, problems)
    good = logs.filter(pl.col("status").is_in(["ok", "partial"]))
    facts.append(f"logs: {logs.height} ({good.height} ok or partial)")
    if good.height < min_logs:
        problems.append(f"logs: {good.height} usable log(s), expected at least {min_logs}")
    for r in good.iter_rows(named=True):
        for table in r["tables"] or []:
            if table != "logs" and not lake.has(table, r["log_id"]):
                problems.append(f"log {r['log_id']}: table {table!r} listed but missing")
    for table in ("imu", "poses", "samples", "goals"):
        keys = lake.keys(table)
        if not keys:
            continue
        orphan = sorted(set(keys) - set(logs["log_id"].to_list()))
        if orphan:
            problems.append(f"{table}: partitions of unknown logs {orphan}")
        df = lake.scan(table).select("log_id", "t_ns").collect()
        facts.append(f"{table}: {df.height} rows over {len(keys)} log(s)")
        for k in keys:
            part = df.filter(pl.col("log_id") == k)["t_ns"]
            if part.len() == 0:
                problems.append(f"{table}/{k}: empty partition")
            elif table in ("imu",) and not part.is_sorted():
                problems.append(f"{table}/{k}: t_ns not sorted")
    if lake.has("poses"):
        ps = lake.scan("poses").select("x", "y", "z").collect()
        if not all(math.isfinite(v) for c in ("x", "y", "z") for v in ps[c].drop_nulls()):
            problems.append("poses: non-finite positions")
    if lake.has("goals") and lake.has("samples"):
        missing = sorted(set(lake.keys("goals")) - set(lake.keys("samples")))
        if missing:
            problems.append(f"goals: logs without samples {missing}")
    if lake.has("runs"):
        runs = lake.read("runs")
        facts.append(f"runs: {runs.height} ({', '.join(sorted(set(runs['kind'].to_list())))})")
        for r in runs.iter_rows(named=True):
            try:
                json.loads(r["metrics"] or "{}")
            except ValueError:
                problems.append(f"runs/{r['run_id']}: metrics is not JSON")
    return problems, facts
