"""`nav2goal ingest` and `nav2goal query` on a multi-topic MCAP; lake read by path."""

from __future__ import annotations

from pathlib import Path

import duckdb
import polars as pl
from typer.testing import CliRunner

from pipelines.cli import app


def test_cli_ingest_then_query(sample_mcap: Path, tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    runner = CliRunner()
    r = runner.invoke(app, ["ingest", str(sample_mcap), "--lake", str(lake), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert "imu" in r.output and "frames" in r.output and "ok" in r.output
    for table in (
        "imu",
        "depth",
        "sonar",
        "mag",
        "frames",
        "cameras",
        "actions",
        "onboard_odom",
        "ground_truth",
        "logs",
    ):
        assert (lake / table).is_dir(), table
    q = runner.invoke(app, ["query", "select count(*) as n from imu", "--lake", str(lake), "--csv"])
    assert q.exit_code == 0 and q.output.strip().splitlines()[-1] == "20"
    # analysts read the lake directly by path, hive-partitioned
    df = pl.scan_parquet(str(lake / "imu" / "**" / "*.parquet"), hive_partitioning=True).collect()
    assert df.height == 20 and df["log_id"].n_unique() == 1
    n = duckdb.sql(
        f"select count(*) from read_parquet('{lake}/frames/*/*.parquet', hive_partitioning=true)"
    ).fetchall()[0][0]
    assert n == 8


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("not a log")
    r = CliRunner().invoke(app, ["ingest", str(bad), "--lake", str(tmp_path / "lake")])
    assert r.exit_code == 1
    assert "not a robot log" in r.output and "Traceback" not in r.output
