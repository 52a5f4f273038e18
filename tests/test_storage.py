"""The lake: schemas, atomic partition writes, readers and SQL."""

from __future__ import annotations

import os
from pathlib import Path

import duckdb
import polars as pl
import pyarrow as pa
import pytest

from storage import TABLES, Lake, SchemaError, conform


def _imu(log_id: str, ts: list[int]) -> dict[str, list[object]]:
    n = len(ts)
    return {
        "log_id": [log_id] * n,
        "t_ns": ts,
        **{c: [0.0] * n for c in ("gx", "gy", "gz", "ax", "ay")},
        "az": [9.81] * n,
    }


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_table_roundtrips_empty_and_one_row(tmp_path: Path, table: str) -> None:
    spec = TABLES[table]
    lake = Lake(tmp_path)
    assert lake.read(table).height == 0
    row = spec.schema.empty_table().to_pylist()
    assert row == []
    key = "k1"
    data = {f.name: [None] for f in spec.schema}
    data[spec.partition_by] = [key]
    t = pa.table({f.name: pa.array(data[f.name], f.type) for f in spec.schema})
    lake.write_partition(table, key, t)
    out = lake.read(table)
    assert out.height == 1 and out[spec.partition_by][0] == key
    assert lake.query(f"select count(*) as n from {table}")["n"][0] == 1


def test_partition_replaced_not_duplicated(tmp_path: Path) -> None:
    lake = Lake(tmp_path)
    lake.write_partition("imu", "a", _imu("a", [3, 1, 2]))
    lake.write_partition("imu", "a", _imu("a", [5, 4]))
    lake.write_partition("imu", "b", _imu("b", [1]))
    df = lake.read("imu").sort("log_id", "t_ns")
    assert df["t_ns"].to_list() == [4, 5, 1]
    assert lake.keys("imu") == ["a", "b"]
    # Sorted by t_ns within a partition, readable with plain polars and DuckDB by path.
    raw = pl.scan_parquet(str(tmp_path / "imu" / "**" / "*.parquet"), hive_partitioning=True)
    assert raw.filter(pl.col("log_id") == "a").collect()["t_ns"].to_list() == [4, 5]
    q = f"select count(*) from read_parquet('{tmp_path}/imu/*/*.parquet', hive_partitioning=true)"
    assert duckdb.sql(q).fetchall() == [(3,)]


def test_failed_transaction_leaves_lake_as_it_was(tmp_path: Path) -> None:
    lake = Lake(tmp_path)
    lake.write_partition("imu", "a", _imu("a", [1, 2]))
    before = lake.content_hash("imu")
    with pytest.raises(RuntimeError), lake.transaction() as tx:
        tx.write("imu", "a", _imu("a", [7, 8, 9]))
        tx.write(
            "depth", "a", {"log_id": ["a"], "t_ns": [1], "pressure_pa": [1e5], "depth_m": [0.0]}
        )
        raise RuntimeError("power cut")
    assert lake.content_hash("imu") == before
    assert lake.keys("depth") == []
    staging = tmp_path / "_staging"
    assert not staging.exists() or os.listdir(staging) == []


def test_streaming_writer_resorts_out_of_order_batches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import storage.lake as lake_mod

    monkeypatch.setattr(lake_mod, "_ROW_GROUP_BYTES", 1)  # one file per batch
    lake = Lake(tmp_path)
    with lake.transaction() as tx:
        w = tx.writer("imu", "a")
        for t in [5, 3, 9, 1]:
            w.write(_imu("a", [t, t + 1]))
    assert lake.read("imu")["t_ns"].to_list() == [1, 2, 3, 4, 5, 6, 9, 10]
    assert len(lake.files("imu", "a")) == 1


def test_conform_names_what_is_wrong() -> None:
    with pytest.raises(SchemaError, match="missing contract column.*'az'"):
        conform("imu", {k: v for k, v in _imu("a", [1]).items() if k != "az"})
    with pytest.raises(SchemaError, match="not declared"):
        conform("imu", {**_imu("a", [1]), "bogus": [1]})
    with pytest.raises(SchemaError, match="does not cast"):
        conform("imu", {**_imu("a", [1]), "gx": ["nope"]})
    with pytest.raises(KeyError, match="unknown lake table"):
        conform("nope", {})


def test_meta_documents(tmp_path: Path) -> None:
    lake = Lake(tmp_path)
    lake.write_meta("stats/goals", {"n": 3})
    assert lake.read_meta("stats/goals") == {"n": 3}
    assert lake.read("imu").height == 0  # _meta is not a table


def test_memory_uri_lake() -> None:
    """The interface takes fsspec URIs: the in-memory filesystem stands in for an object store."""
    lake = Lake("memory://lake-test")
    lake.write_partition("imu", "a", _imu("a", [2, 1]))
    assert lake.keys("imu") == ["a"]
    assert lake.read_arrow("imu", "a").column("t_ns").to_pylist() == [1, 2]
