"""Row buffers per lake table, flushed in batches to the lake's streaming partition writers."""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable
from typing import Any, Protocol

import pyarrow as pa

from storage import schema_of

__all__ = ["Sink", "TABLE_COLUMNS", "WriterFactory"]

#: column order of the row tuples converters emit (``log_id`` is added on flush)
TABLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "imu": ("t_ns", "gx", "gy", "gz", "ax", "ay", "az"),
    "depth": ("t_ns", "pressure_pa", "depth_m"),
    "sonar": ("t_ns", "range_m", "valid", "min_range_m", "max_range_m", "fov_rad"),
    "mag": ("t_ns", "mx", "my", "mz"),
    "cameras": (
        "camera",
        "t_ns",
        "width",
        "height",
        "fx",
        "fy",
        "cx",
        "cy",
        "distortion_model",
        "d",
    ),
    "frames": ("camera", "t_ns", "frame_idx", "width", "height", "encoding", "image"),
    "actions": ("t_ns", "yaw_class", "pitch_class", "source"),
    "onboard_odom": ("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz"),
    "ground_truth": ("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz"),
}


class _Writer(Protocol):
    def write(self, data: pa.Table) -> None: ...


WriterFactory = Callable[[str], _Writer]


class _LazyId(Protocol):
    @property
    def value(self) -> str: ...


_LogIdLike = str | _LazyId


class _Background:
    """One worker thread that runs the partition writes (Parquet encoding releases the GIL,
    so writing overlaps with reading and decoding). At most ``depth`` batches wait."""

    def __init__(self, depth: int = 2) -> None:
        self._q: queue.Queue[tuple[_Writer, pa.Table] | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._t = threading.Thread(target=self._run, name="ingest-writer", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            if self._error is None:
                try:
                    item[0].write(item[1])
                except BaseException as e:  # re-raised in the caller's thread
                    self._error = e

    def put(self, w: _Writer, t: pa.Table) -> None:
        self._raise()
        self._q.put((w, t))

    def join(self) -> None:
        if self._t.is_alive():
            self._q.put(None)
            self._t.join()
        self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            e, self._error = self._error, None
            raise e


class Sink:
    """Buffers rows per table; writes a batch when ``batch_rows`` rows or ``batch_bytes``
    image bytes are held, so memory stays bounded whatever the log's length. Writes run on a
    background thread; :meth:`close` (or :meth:`abort`) waits for it."""

    def __init__(
        self, log_id: _LogIdLike, writer_for: WriterFactory, batch_rows: int, batch_bytes: int
    ):
        self._log_id = log_id
        self._writer_for = writer_for
        self._writers: dict[str, _Writer] = {}
        self._bg = _Background()
        self._rows: dict[str, list[tuple[Any, ...]]] = {t: [] for t in TABLE_COLUMNS}
        self._bytes = 0
        self.batch_rows = batch_rows
        self.batch_bytes = batch_bytes
        self.counts: dict[str, int] = {}

    def add(self, table: str, row: tuple[Any, ...]) -> None:
        rows = self._rows[table]
        rows.append(row)
        if len(rows) >= self.batch_rows:
            self.flush(table)

    def add_image(self, row: tuple[Any, ...], nbytes: int) -> None:
        self._rows["frames"].append(row)
        self._bytes += nbytes
        if self._bytes >= self.batch_bytes or len(self._rows["frames"]) >= self.batch_rows:
            self.flush("frames")

    def flush(self, table: str) -> None:
        rows = self._rows[table]
        if not rows:
            return
        schema = schema_of(table)
        cols = TABLE_COLUMNS[table]
        log_id = self._log_id if isinstance(self._log_id, str) else self._log_id.value
        arrays = {"log_id": pa.array([log_id] * len(rows), pa.string())}
        for name, values in zip(cols, zip(*rows, strict=True), strict=True):
            arrays[name] = pa.array(values, type=schema.field(name).type)
        w = self._writers.get(table)
        if w is None:
            w = self._writers[table] = self._writer_for(table)
        self._bg.put(w, pa.table(arrays))
        self.counts[table] = self.counts.get(table, 0) + len(rows)
        self._rows[table] = []
        if table == "frames":
            self._bytes = 0

    def close(self) -> dict[str, int]:
        """Flush everything; returns rows written per table."""
        try:
            for t in TABLE_COLUMNS:
                self.flush(t)
        finally:
            self._bg.join()
        return dict(self.counts)

    def abort(self) -> None:
        """Stop the writer thread without flushing (after an error)."""
        with contextlib.suppress(BaseException):  # the first error is already propagating
            self._bg.join()
