"""Row buffers per lake table, flushed in batches to the lake's streaming partition writers."""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable
from typing import Any, Protocol, TypeAlias

import pyarrow as pa

from pipelines.ingest.columns import array, binary_views, repeat_string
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
_Column: TypeAlias = pa.Array | pa.ChunkedArray
#: image bytes of one frames batch at most (the binary column has 32-bit offsets)
_MAX_IMAGE_BATCH = 1 << 30


class _Background:
    """One worker thread that runs the partition writes (Parquet encoding releases the GIL,
    so writing overlaps with reading and decoding). At most ``depth`` batches wait.

    The log id (and with it each table's partition writer) is resolved here, so the reading
    thread never waits for the log's hash: only this thread does, before its first write.
    """

    def __init__(self, log_id: _LogIdLike, writer_for: WriterFactory, depth: int = 3) -> None:
        self._log_id = log_id
        self._writer_for = writer_for
        self._writers: dict[str, _Writer] = {}
        self._q: queue.Queue[tuple[str, dict[str, _Column], int] | None] = queue.Queue(
            maxsize=depth
        )
        self._error: BaseException | None = None
        self._t = threading.Thread(target=self._run, name="ingest-writer", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            if self._error is None:
                try:
                    self._write(*item)
                except BaseException as e:  # re-raised in the caller's thread
                    self._error = e

    def _write(self, table: str, arrays: dict[str, _Column], n: int) -> None:
        log_id = self._log_id if isinstance(self._log_id, str) else self._log_id.value
        w = self._writers.get(table)
        if w is None:
            w = self._writers[table] = self._writer_for(table)
        cols = {"log_id": repeat_string(log_id, n), **arrays}
        w.write(pa.Table.from_arrays(list(cols.values()), names=list(cols)))

    def put(self, table: str, arrays: dict[str, _Column], n: int) -> None:
        self._raise()
        self._q.put((table, arrays, n))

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
    background thread; :meth:`close` (or :meth:`abort`) waits for it.

    Images may be memoryviews of the payloads (no copy until the column is built); the
    buffers they keep alive (decompressed chunks) count toward ``batch_bytes``.
    """

    def __init__(
        self, log_id: _LogIdLike, writer_for: WriterFactory, batch_rows: int, batch_bytes: int
    ):
        self._bg = _Background(log_id, writer_for)
        self._rows: dict[str, list[tuple[Any, ...]]] = {t: [] for t in TABLE_COLUMNS}
        self._bytes = 0
        self._owner: object = None
        self.batch_rows = batch_rows
        self.batch_bytes = min(batch_bytes, _MAX_IMAGE_BATCH)
        self.counts: dict[str, int] = {}

    def add(self, table: str, row: tuple[Any, ...]) -> None:
        rows = self._rows[table]
        rows.append(row)
        if len(rows) >= self.batch_rows:
            self.flush(table)

    def add_image(self, row: tuple[Any, ...], image: bytes | memoryview) -> None:
        """``row`` ends with the image bytes (``image``, bytes or a memoryview)."""
        n = len(image)
        if isinstance(image, memoryview) and image.obj is not None:
            if image.obj is not self._owner:
                self._owner = image.obj
                n = memoryview(image.obj).nbytes
            else:
                n = 0
        if self._bytes and self._bytes + n > _MAX_IMAGE_BATCH:
            self.flush("frames")
        self._rows["frames"].append(row)
        self._bytes += n
        if self._bytes >= self.batch_bytes or len(self._rows["frames"]) >= self.batch_rows:
            self.flush("frames")

    def flush(self, table: str) -> None:
        rows = self._rows[table]
        if not rows:
            return
        schema = schema_of(table)
        cols = TABLE_COLUMNS[table]
        columns = dict(zip(cols, zip(*rows, strict=True), strict=True))
        images = columns.pop("image", None)
        arrays: dict[str, _Column] = {
            name: array(values, schema.field(name).type) for name, values in columns.items()
        }
        if images is not None:
            # In place while the buffers they keep alive are mostly image bytes; a copy
            # (compact) where small images would pin large decompressed chunks.
            nbytes = sum(len(v) for v in images)
            in_place = self._bytes <= 2 * nbytes + (1 << 20)
            arrays["image"] = (
                binary_views(images) if in_place else array(images, schema.field("image").type)
            )
        self._bg.put(table, arrays, len(rows))
        self.counts[table] = self.counts.get(table, 0) + len(rows)
        self._rows[table] = []
        if table == "frames":
            self._bytes = 0
            self._owner = None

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
