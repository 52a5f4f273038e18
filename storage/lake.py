"""The lake: hive-partitioned Parquet tables under one root (a folder or an fsspec URI).

This module alone knows the layout::

    <root>/<table>/<key>=<value>/part-<n>.parquet     data (key is log_id for most tables)
    <root>/_staging/<uuid>/...                        partitions being written (never read)
    <root>/_meta/<name>.json                          statistics and small documents

Writes are atomic per partition: a partition is written in full under ``_staging`` and then
renamed into place, replacing any earlier version, so a reader never sees half a partition.
A :class:`Transaction` stages several partitions (all tables of one log) and publishes them
together, the ``logs`` manifest last. Readers return polars LazyFrames.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import fsspec
import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from storage.errors import LakeError, SchemaError
from storage.schemas import TABLES, TableSpec, spec_of

__all__ = ["Lake", "Transaction", "PartitionWriter", "conform"]

_STAGING = "_staging"
_META = "_meta"
_ROW_GROUP_BYTES = 64 << 20


def conform(table: str, data: pa.Table | pl.DataFrame | Mapping[str, Any]) -> pa.Table:
    """Cast ``data`` to the table's schema: contract columns required, extensions null-filled.

    Raises :class:`SchemaError` naming the table and column on a missing contract column, an
    undeclared column or a value that does not cast.
    """
    spec = spec_of(table)
    if isinstance(data, pl.DataFrame):
        data = data.to_arrow()
    elif not isinstance(data, pa.Table):
        data = pa.table(dict(data))
    names = set(data.column_names)
    missing = [c for c in spec.required if c not in names]
    if missing:
        raise SchemaError(f"table {table!r}: missing contract column(s) {missing}")
    unknown = sorted(names - set(spec.schema.names))
    if unknown:
        raise SchemaError(
            f"table {table!r}: column(s) {unknown} are not declared in storage/schemas.py"
        )
    cols = []
    for field in spec.schema:
        if field.name in names:
            col = data.column(field.name)
            if not col.type.equals(field.type):
                try:
                    col = col.cast(field.type)
                except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as e:
                    raise SchemaError(
                        f"table {table!r}: column {field.name!r} of type {col.type} "
                        f"does not cast to {field.type}: {e}"
                    ) from None
            cols.append(col)
        else:
            cols.append(pa.nulls(data.num_rows, field.type))
    return pa.Table.from_arrays(cols, schema=spec.schema)


def _sort(spec: TableSpec, t: pa.Table) -> pa.Table:
    """``t`` in the table's sort order; no copy where it is sorted already."""
    if not spec.sort_by or t.num_rows < 2:
        return t
    if len(spec.sort_by) == 1:
        col = t.column(spec.sort_by[0])
        if col.null_count == 0 and pc.all(pc.greater_equal(col[1:], col[:-1])).as_py():
            return t
    return t.sort_by([(c, "ascending") for c in spec.sort_by])


def _compression(spec: TableSpec) -> dict[str, str]:
    # Image bytes are JPEG/PNG already: compressing them again costs CPU and saves nothing.
    return {f.name: ("none" if f.type == pa.binary() else "zstd") for f in spec.schema}


class PartitionWriter:
    """Streams record batches into one staged partition, in bounded memory.

    Rows are buffered up to about 64 MiB and written as one Parquet file per flush. If the
    batches arrive out of the table's sort order, the partition is re-sorted on close with
    DuckDB (which spills to disk), so the published partition is always sorted.
    """

    def __init__(self, lake: Lake, spec: TableSpec, key: str, staged: str) -> None:
        self._lake = lake
        self.spec = spec
        self.key = key
        self._dir = staged
        self._buf: list[pa.Table] = []
        self._buf_bytes = 0
        self._n_files = 0
        self.rows = 0
        self._last: tuple[Any, ...] | None = None
        self._ordered = True
        self.closed = False

    def write(self, data: pa.Table | pl.DataFrame | Mapping[str, Any]) -> None:
        t = _sort(self.spec, conform(self.spec.name, data))
        if t.num_rows == 0:
            return
        if self.spec.sort_by:
            first = tuple(t.column(c)[0].as_py() for c in self.spec.sort_by)
            if self._last is not None and first < self._last:
                self._ordered = False
            self._last = tuple(t.column(c)[-1].as_py() for c in self.spec.sort_by)
        self._buf.append(t)
        self._buf_bytes += t.nbytes
        self.rows += t.num_rows
        if self._buf_bytes >= _ROW_GROUP_BYTES:
            self._flush()

    def _flush(self) -> None:
        if not self._buf:
            return
        t = pa.concat_tables(self._buf)
        self._buf, self._buf_bytes = [], 0
        path = f"{self._dir}/part-{self._n_files:05d}.parquet"
        self._lake._write_parquet(self.spec, t, path)
        self._n_files += 1

    def close(self) -> None:
        """Write what is buffered; the staged partition is then complete and sorted."""
        if self.closed:
            return
        self.closed = True
        if self._n_files == 0:
            # Everything fit in the buffer: sort it in memory and write one file.
            self._buf = [
                _sort(self.spec, pa.concat_tables(self._buf or [self.spec.schema.empty_table()]))
            ]
            self._flush()
            return
        self._flush()
        if not self._ordered:
            self._lake._resort(self.spec, self._dir, self._n_files)
            self._n_files = 1


class Transaction:
    """Stages partitions and publishes them together on commit (``logs`` last).

    Use as a context manager: an exception inside the block discards everything staged and
    leaves the lake exactly as it was.
    """

    def __init__(self, lake: Lake) -> None:
        self.lake = lake
        self._id = uuid.uuid4().hex
        self._root = lake._uri(_STAGING, self._id)
        self._staged: dict[tuple[str, str], str] = {}
        self._writers: list[PartitionWriter] = []
        self._deletes: set[tuple[str, str]] = set()
        self.done = False

    def writer(self, table: str, key: str) -> PartitionWriter:
        """A streaming writer for partition ``key`` of ``table`` (replaces it on commit)."""
        spec = spec_of(table)
        _check_key(key)
        if (table, key) in self._staged:
            raise LakeError(f"partition {table}/{spec.partition_by}={key} staged twice")
        staged = f"{self._root}/{table}/{spec.partition_by}={key}"
        self.lake._fs.makedirs(staged, exist_ok=True)
        self._staged[(table, key)] = staged
        w = PartitionWriter(self.lake, spec, key, staged)
        self._writers.append(w)
        return w

    def write(self, table: str, key: str, data: pa.Table | pl.DataFrame | Mapping[str, Any]) -> int:
        """Stage a whole partition at once; returns its row count."""
        w = self.writer(table, key)
        w.write(data)
        w.close()
        return w.rows

    def delete(self, table: str, key: str) -> None:
        """Remove partition ``key`` of ``table`` on commit (a no-op where it does not exist)."""
        self._deletes.add((table, key))

    def commit(self) -> None:
        for w in self._writers:
            w.close()
        order = sorted(self._staged, key=lambda tk: tk[0] == "logs")
        for table, key in self._deletes - set(self._staged):
            self.lake._remove(self.lake._partition_uri(table, key))
        for table, key in order:
            self.lake._publish(self._staged[(table, key)], self.lake._partition_uri(table, key))
        self._cleanup()
        self.done = True

    def abort(self) -> None:
        self._cleanup()
        self.done = True

    def _cleanup(self) -> None:
        self.lake._remove(self._root)

    def __enter__(self) -> Transaction:
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.done:
            return
        if et is None:
            self.commit()
        else:
            self.abort()


def _check_key(key: str) -> None:
    if not key or "/" in key or "=" in key or key.startswith((".", "_")):
        raise LakeError(f"invalid partition key {key!r}")


class Lake:
    """A lake rooted at a local folder (default) or any fsspec URI (``s3://bucket/lake``)."""

    def __init__(self, root: str | os.PathLike[str], storage_options: dict[str, Any] | None = None):
        root_s = os.fspath(root)
        self.storage_options = dict(storage_options or {})
        self._fs, path = fsspec.core.url_to_fs(root_s, **self.storage_options)
        self._local = self._fs.protocol in ("file", ("file", "local"), "local") or (
            isinstance(self._fs.protocol, tuple) and "file" in self._fs.protocol
        )
        if self._local:
            path = str(Path(path).resolve())
            self.root = path
        else:
            self.root = root_s.rstrip("/")
        self._path = path.rstrip("/")

    def __repr__(self) -> str:
        return f"Lake({self.root!r})"

    # --- layout (the only place that builds lake paths) -------------------------------
    def _uri(self, *parts: str) -> str:
        return "/".join([self._path, *parts])

    def _table_uri(self, table: str) -> str:
        spec_of(table)
        return self._uri(table)

    def _partition_uri(self, table: str, key: str) -> str:
        _check_key(key)
        return self._uri(table, f"{spec_of(table).partition_by}={key}")

    def _scan_uri(self, path: str) -> str:
        """A path as polars/DuckDB want it (with the protocol for remote stores)."""
        if self._local:
            return path
        proto = self._fs.protocol if isinstance(self._fs.protocol, str) else self._fs.protocol[0]
        return f"{proto}://{path}"

    # --- writing ------------------------------------------------------------------------
    def transaction(self) -> Transaction:
        return Transaction(self)

    def write_partition(
        self, table: str, key: str, data: pa.Table | pl.DataFrame | Mapping[str, Any]
    ) -> int:
        """Atomically replace partition ``key`` of ``table`` with ``data``; returns rows."""
        with self.transaction() as tx:
            return tx.write(table, key, data)

    def delete_partition(self, table: str, key: str) -> None:
        self._remove(self._partition_uri(table, key))

    def _write_parquet(self, spec: TableSpec, t: pa.Table, path: str) -> None:
        kwargs: dict[str, Any] = {
            "compression": _compression(spec),
            "row_group_size": max(1, min(t.num_rows, 1 << 20)),
            "use_dictionary": ["log_id", "camera", "encoding", "source", "solver", "kind"],
            # Min/max of image bytes help no reader and cost a pass over them.
            "write_statistics": [f.name for f in spec.schema if f.type != pa.binary()],
        }
        if self._local:
            # Arrow's own file writes: no Python file object (no GIL, one copy fewer).
            pq.write_table(t, path, **kwargs)
            return
        with self._fs.open(path, "wb") as f:
            pq.write_table(t, f, **kwargs)

    def _resort(self, spec: TableSpec, staged: str, n_files: int) -> None:
        import duckdb

        tmpdir = self._uri(_STAGING, f"sort-{uuid.uuid4().hex}")
        self._fs.makedirs(tmpdir, exist_ok=True)
        con = duckdb.connect()
        try:
            if not self._local:
                con.register_filesystem(self._fs)
            con.execute("SET memory_limit='1GB'")
            con.execute("SET preserve_insertion_order=true")
            if self._local:
                con.execute(f"SET temp_directory='{tmpdir}'")
            files = [self._scan_uri(f"{staged}/part-{i:05d}.parquet") for i in range(n_files)]
            order = ", ".join(spec.sort_by)
            out = self._scan_uri(f"{tmpdir}/sorted.parquet")
            con.execute(
                f"COPY (SELECT * FROM read_parquet({files!r}) ORDER BY {order}) "
                f"TO '{out}' (FORMAT parquet, COMPRESSION zstd)"
            )
        finally:
            con.close()
        for i in range(n_files):
            self._fs.rm(f"{staged}/part-{i:05d}.parquet")
        # Re-cast through pyarrow so the published file has exactly the table's schema.
        pf = pq.ParquetFile(self._fs.open(f"{tmpdir}/sorted.parquet", "rb"))
        with self._fs.open(f"{staged}/part-00000.parquet", "wb") as f:
            writer = pq.ParquetWriter(f, spec.schema, compression=_compression(spec))
            for batch in pf.iter_batches(batch_size=4096):
                writer.write_table(conform(spec.name, pa.Table.from_batches([batch])))
            writer.close()
        self._remove(tmpdir)

    def _publish(self, staged: str, final: str) -> None:
        parent = final.rsplit("/", 1)[0]
        self._fs.makedirs(parent, exist_ok=True)
        if self._local:
            trash = None
            if os.path.exists(final):
                trash = self._uri(_STAGING, f"trash-{uuid.uuid4().hex}")
                os.makedirs(os.path.dirname(trash), exist_ok=True)
                os.replace(final, trash)
            os.replace(staged, final)
            if trash:
                shutil.rmtree(trash, ignore_errors=True)
        else:
            if self._fs.exists(final):
                self._fs.rm(final, recursive=True)
            self._fs.mv(staged, final, recursive=True)

    def _remove(self, path: str) -> None:
        if self._local:
            shutil.rmtree(path, ignore_errors=True)
        elif self._fs.exists(path):
            self._fs.rm(path, recursive=True)

    # --- reading ------------------------------------------------------------------------
    def keys(self, table: str) -> list[str]:
        """Partition keys present for ``table`` (e.g. the log ids that have IMU data)."""
        base = self._table_uri(table)
        if not self._fs.exists(base):
            return []
        prefix = f"{spec_of(table).partition_by}="
        out = []
        for p in self._fs.ls(base, detail=False):
            name = str(p).rstrip("/").rsplit("/", 1)[-1]
            if name.startswith(prefix):
                out.append(name[len(prefix) :])
        return sorted(out)

    def has(self, table: str, key: str | None = None) -> bool:
        return (key in self.keys(table)) if key is not None else bool(self.keys(table))

    def files(self, table: str, key: str | None = None) -> list[str]:
        """Parquet files of a table (or one partition), sorted by path."""
        keys = [key] if key is not None else self.keys(table)
        out: list[str] = []
        for k in keys:
            part = self._partition_uri(table, k)
            if self._fs.exists(part):
                out += sorted(
                    str(p) for p in self._fs.ls(part, detail=False) if str(p).endswith(".parquet")
                )
        return out

    def scan(self, table: str, key: str | Sequence[str] | None = None) -> pl.LazyFrame:
        """A LazyFrame over ``table`` (all partitions, or the given key(s)), hive columns kept."""
        spec = spec_of(table)
        keys = [key] if isinstance(key, str) else key
        files: list[str] = []
        for k in keys if keys is not None else [None]:
            files += self.files(table, k)
        schema = pl.DataFrame(spec.schema.empty_table()).schema
        if not files:
            return pl.LazyFrame(schema=schema)
        return pl.scan_parquet(
            [self._scan_uri(f) for f in files],
            schema=schema,
            hive_partitioning=False,
            missing_columns="insert",
            extra_columns="ignore",
            storage_options=self.storage_options or None,
        )

    def read(self, table: str, key: str | Sequence[str] | None = None) -> pl.DataFrame:
        return self.scan(table, key).collect()

    def read_arrow(self, table: str, key: str) -> pa.Table:
        files = self.files(table, key)
        if not files:
            return spec_of(table).schema.empty_table()
        return pa.concat_tables([pq.read_table(self._fs.open(f, "rb")) for f in files])

    def iter_batches(
        self, table: str, key: str, columns: Sequence[str] | None = None, batch_size: int = 1024
    ) -> Iterator[pa.RecordBatch]:
        """Stream one partition in record batches (for image tables too large to hold)."""
        for f in self.files(table, key):
            with self._fs.open(f, "rb") as fh:
                yield from pq.ParquetFile(fh).iter_batches(
                    batch_size=batch_size, columns=list(columns) if columns else None
                )

    def content_hash(self, table: str, key: str | Sequence[str] | None = None) -> str:
        """SHA-256 over the bytes of a table's (or partitions') files, for lineage."""
        h = hashlib.sha256()
        keys = [key] if isinstance(key, str) else (key if key is not None else self.keys(table))
        for k in sorted(keys):
            for f in self.files(table, k):
                h.update(f"{table}/{k}/{f.rsplit('/', 1)[-1]}\n".encode())
                with self._fs.open(f, "rb") as fh:
                    while chunk := fh.read(1 << 20):
                        h.update(chunk)
        return h.hexdigest()

    # --- small documents ----------------------------------------------------------------
    def write_meta(self, name: str, obj: Any) -> None:
        """Atomically write ``_meta/<name>.json`` (statistics, split manifests, ...)."""
        if not name or ".." in name.split("/"):
            raise LakeError(f"invalid meta name {name!r}")
        final = self._uri(_META, f"{name}.json")
        self._fs.makedirs(final.rsplit("/", 1)[0], exist_ok=True)
        tmp = f"{final}.{uuid.uuid4().hex}.tmp"
        with self._fs.open(tmp, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=True, default=str)
        if self._local:
            os.replace(tmp, final)
        else:
            self._fs.mv(tmp, final)

    def read_meta(self, name: str) -> Any:
        path = self._uri(_META, f"{name}.json")
        if not self._fs.exists(path):
            raise LakeError(f"{self.root}: no {_META}/{name}.json")
        with self._fs.open(path, "r") as f:
            return json.load(f)

    # --- SQL ----------------------------------------------------------------------------
    def duckdb(self) -> Any:
        """A DuckDB connection with every lake table registered as a view of the same name."""
        import duckdb

        con = duckdb.connect()
        if not self._local:
            con.register_filesystem(self._fs)
        for name, spec in TABLES.items():
            if self.keys(name):
                glob = self._scan_uri(self._uri(name, "*", "*.parquet"))
                con.execute(
                    f"CREATE VIEW {name} AS SELECT * FROM read_parquet('{glob}', "
                    "hive_partitioning=true, union_by_name=true)"
                )
            else:
                con.register(f"_empty_{name}", spec.schema.empty_table())
                con.execute(f"CREATE VIEW {name} AS SELECT * FROM _empty_{name}")
        return con

    def query(self, sql: str) -> pl.DataFrame:
        """Run SQL over the lake with DuckDB; returns a polars DataFrame."""
        con = self.duckdb()
        try:
            return pl.from_arrow(con.sql(sql).to_arrow_table())  # type: ignore[return-value]
        finally:
            con.close()
