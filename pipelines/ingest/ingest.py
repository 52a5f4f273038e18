"""The ingest stage's I/O shell: a log in, its contract tables and a ``logs`` row out.

One transaction per log: every table partition and the manifest row are staged and published
together, so an error leaves the lake exactly as it was. Memory is bounded: messages stream
from the source through the converters into batched partition writers.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import polars as pl
import pyarrow as pa

from pipelines.ingest.columns import array
from pipelines.ingest.config import IngestConfig, TopicMap, load_topic_map
from pipelines.ingest.convert import Converter, make_converter
from pipelines.ingest.decode import Decoder, make_decoder, make_field_decoder
from pipelines.ingest.detect import hash_files, log_files, log_id_of, open_log
from pipelines.ingest.errors import IngestError, NotALogError, UnsupportedEncodingError
from pipelines.ingest.progress import IngestProgress
from pipelines.ingest.sink import TABLE_COLUMNS, Sink
from pipelines.ingest.stream import ChannelInfo, LogSource
from pipelines.ingest.topics import Assignment, resolve_topics
from pipelines.version import PIPELINE_VERSION
from storage import Lake, schema_of

__all__ = ["IngestResult", "ingest_log", "ingest_logs", "InternalIngestError"]

_PROGRESS_EVERY = 4096


#: a converted channel: decoder, the converter's feed taking what it decodes, the converter
_Route = tuple[Decoder, Callable[[Any, int], None], Converter]


class InternalIngestError(IngestError):
    """An unexpected failure while ingesting (a bug): the log and the cause are named."""


@dataclass(frozen=True)
class IngestResult:
    """What one ingest did. ``skipped``: the same bytes were already in the lake (no-op)."""

    log_id: str
    source: str
    status: str
    n_messages: int
    rows: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    format: str = ""
    bytes: int = 0
    seconds: float = 0.0
    skipped: bool = False
    error: str | None = None


def _config_hash(cfg: IngestConfig, topic_map: TopicMap | None) -> str:
    doc = {
        "v": PIPELINE_VERSION,
        "config": cfg.model_dump(exclude={"force"}),
        "topics": topic_map.model_dump() if topic_map else None,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


class _Router:
    """Channel key -> (decoder, converter) for converted channels, None for the rest."""

    def __init__(
        self, assignments: dict[str, Assignment], cfg: IngestConfig, sink: Sink, warnings: list[str]
    ) -> None:
        self.assignments = assignments
        self.cfg = cfg
        self.sink = sink
        self.warnings = warnings
        self.converters: dict[str, Converter] = {}
        self.routes: dict[int, _Route | None] = {}
        self._bad_topics: set[str] = set()

    def add(self, ch: ChannelInfo) -> _Route | None:
        a = self.assignments.get(ch.topic)
        route: _Route | None = None
        if a is not None and ch.topic not in self._bad_topics:
            if ch.msgtype and ch.msgtype != a.msgtype:
                self.warnings.append(
                    f"topic {ch.topic!r}: channel {ch.key} has type {ch.msgtype!r}, not "
                    f"{a.msgtype!r}; its messages are not converted"
                )
            else:
                try:
                    dec = make_decoder(ch, a.msgtype)
                except UnsupportedEncodingError as e:
                    if a.explicit:
                        raise
                    self._bad_topics.add(ch.topic)
                    self.warnings.append(f"{e}; topic not converted")
                else:
                    conv = self.converters.get(ch.topic)
                    if conv is None:
                        conv = self.converters[ch.topic] = make_converter(
                            a.table,
                            topic=ch.topic,
                            msgtype=a.msgtype,
                            config=self.cfg,
                            sink=self.sink,
                            camera=a.camera,
                            accel_units=a.accel_units,
                        )
                    fields = conv.fields()
                    fast = make_field_decoder(ch, a.msgtype, fields) if fields else None
                    route = (
                        (fast, conv.feed_fields, conv)
                        if fast is not None
                        else (dec, conv.feed, conv)
                    )
        self.routes[ch.key] = route
        return route


def _stream(
    source: LogSource, router: _Router, prog: IngestProgress
) -> tuple[int, int | None, int | None, int]:
    """Run every message through the router; returns (n, start_ns, end_ns, n_unknown)."""
    routes = router.routes
    n = 0
    unknown = 0
    lo: int | None = None
    hi: int | None = None
    for key, t, data in source.messages():
        n += 1
        if lo is None or t < lo:
            lo = t
        if hi is None or t > hi:
            hi = t
        if n % _PROGRESS_EVERY == 0:
            prog.update(source.bytes_done, n)
        try:
            route = routes[key]
        except KeyError:
            ch = source.channels().get(key)
            if ch is None:
                unknown += 1
                continue
            route = router.add(ch)
        if route is None:
            continue
        dec, feed, conv = route
        try:
            feed(dec(data), t)
        except Exception as e:  # a damaged payload: rosbags/numpy raise many types
            conv.failed(e)
    prog.update(source.bytes_total, n)
    return n, lo, hi, unknown


def ingest_log(
    path: str | os.PathLike[str],
    lake_root: str | os.PathLike[str],
    *,
    topic_map: TopicMap | str | os.PathLike[str] | None = None,
    config: IngestConfig | None = None,
    progress: bool = False,
) -> IngestResult:
    """Ingest one log (MCAP, ROS 1 bag, rosbag2 folder or .db3) into the lake at ``lake_root``.

    Re-ingesting the same bytes with the same config is a no-op (``skipped=True``). Raises
    :class:`IngestError` (a specific subclass) on bad input; the lake is then unchanged.
    """
    try:
        return _ingest(path, lake_root, topic_map, config or IngestConfig(), progress)
    except IngestError:
        raise
    except Exception as e:
        raise InternalIngestError(
            f"{os.fspath(path)}: unexpected {type(e).__name__} while ingesting: {e}"
        ) from e


def _ingest(
    path: str | os.PathLike[str],
    lake_root: str | os.PathLike[str],
    topic_map_in: TopicMap | str | os.PathLike[str] | None,
    config: IngestConfig,
    progress: bool,
) -> IngestResult:
    t0 = time.perf_counter()
    topic_map = (
        load_topic_map(os.fspath(topic_map_in))
        if isinstance(topic_map_in, str | os.PathLike)
        else topic_map_in
    )
    cfg = topic_map.apply(config) if topic_map else config
    p = Path(path)
    source = open_log(p, max_record_bytes=cfg.max_record_bytes)
    try:
        files = log_files(p if p.name != "metadata.yaml" else p.parent)
        nbytes = sum(f.stat().st_size for f in files)
        lake = Lake(lake_root)
        chash = _config_hash(cfg, topic_map)
        # A log of the same size already in the lake is probably this one: hash first so a
        # re-ingest costs one read. Otherwise hash on a thread while the log streams.
        hasher = _Hasher(files)
        if not cfg.force and _same_size_in_lake(lake, nbytes):
            sha = hasher.result()
            prev = _previous(lake, log_id_of(sha), sha, chash)
            if prev is not None:
                return _skipped(lake, prev, p, nbytes, t0)
        else:
            hasher.start()
        channels = source.channels()
        assignments, warnings = resolve_topics(channels, topic_map, cfg.auto_detect)
        ids = _LogId(hasher)
        with lake.transaction() as tx, IngestProgress(p.name, source.bytes_total, progress) as prog:
            sink = Sink(ids, lambda t: tx.writer(t, ids.value), cfg.batch_rows, cfg.batch_bytes)
            try:
                router = _Router(assignments, cfg, sink, warnings)
                for ch in channels.values():
                    router.add(ch)
                n, lo, hi, unknown = _stream(source, router, prog)
                for conv in router.converters.values():
                    warnings += conv.finish()
                rows = sink.close()
            except BaseException:
                sink.abort()
                raise
            if unknown:
                warnings.append(f"{unknown} message(s) on undeclared channels (not converted)")
            warnings += source.warnings
            if (
                source.claimed_messages is not None
                and not source.partial
                and source.claimed_messages != n
            ):
                warnings.append(
                    f"the container claims {source.claimed_messages} messages; {n} were read"
                )
            sha = hasher.result()
            log_id = log_id_of(sha)
            if not cfg.force and log_id in lake.keys("logs"):
                prev = _previous(lake, log_id, sha, chash)
                if prev is not None:
                    tx.abort()
                    return _skipped(lake, prev, p, nbytes, t0)
            status = "partial" if source.partial else "ok"
            if source.partial:
                warnings.append(
                    f"log is incomplete: ingested the {n} message(s) that could be read"
                )
            for t in TABLE_COLUMNS:
                if t not in rows:
                    tx.delete(t, log_id)
            topics = sorted({ch.topic for ch in source.channels().values()})
            tx.write(
                "logs",
                log_id,
                _row_table(
                    "logs",
                    {
                        "log_id": [log_id],
                        "source_uri": [p.resolve().as_uri()],
                        "sha256": [sha],
                        "bytes": [nbytes],
                        "start_ns": [lo],
                        "end_ns": [hi],
                        "n_messages": [n],
                        "topics": [topics],
                        "status": [status],
                        "warnings": [warnings],
                        "pipeline_version": [PIPELINE_VERSION],
                        "ingested_at": [datetime.now(UTC)],
                        "format": [source.format],
                        "n_converted": [sum(rows.values())],
                        "tables": [sorted(rows)],
                        "metadata_json": [json.dumps(source.metadata, sort_keys=True)],
                        "config_hash": [chash],
                    },
                ),
            )
        return IngestResult(
            log_id=log_id,
            source=str(p),
            status=status,
            n_messages=n,
            rows=rows,
            warnings=tuple(warnings),
            format=source.format,
            bytes=nbytes,
            seconds=time.perf_counter() - t0,
        )
    finally:
        source.close()


def _row_table(table: str, columns: dict[str, list[Any]]) -> pa.Table:
    """Columns of Python values as a table of ``table``'s types (no pandas import)."""
    schema = schema_of(table)
    return pa.Table.from_arrays(
        [array(v, schema.field(name).type) for name, v in columns.items()], names=list(columns)
    )


class _Hasher:
    """SHA-256 of the log's files, computed now (``result``) or on a thread (``start``)."""

    def __init__(self, files: list[Path]) -> None:
        self.files = files
        self._sha: str | None = None
        self._err: OSError | None = None
        self._t: threading.Thread | None = None

    def _run(self) -> None:
        try:
            self._sha = hash_files(self.files)
        except OSError as e:
            self._err = e

    def start(self) -> None:
        self._t = threading.Thread(target=self._run, name="ingest-hash", daemon=True)
        self._t.start()

    def result(self) -> str:
        if self._t is not None:
            self._t.join()
        elif self._sha is None and self._err is None:
            self._run()
        if self._err is not None:
            raise NotALogError(f"{self.files[0]}: cannot read ({self._err.strerror})")
        assert self._sha is not None
        return self._sha


class _LogId:
    """The log id, resolved (waiting for the hash) when the first batch is written."""

    def __init__(self, hasher: _Hasher) -> None:
        self._h = hasher

    @property
    def value(self) -> str:
        return log_id_of(self._h.result())


def _same_size_in_lake(lake: Lake, nbytes: int) -> bool:
    if not lake.keys("logs"):
        return False
    n = lake.scan("logs").filter(pl.col("bytes") == nbytes).select(pl.len()).collect().item()
    return int(n) > 0


def _skipped(lake: Lake, prev: dict[str, Any], p: Path, nbytes: int, t0: float) -> IngestResult:
    log_id = str(prev["log_id"])
    return IngestResult(
        log_id=log_id,
        source=str(p),
        status=str(prev["status"]),
        n_messages=int(prev["n_messages"]),
        rows={
            t: lake.scan(t, log_id).select(pl.len()).collect().item() for t in prev["tables"] or []
        },
        warnings=tuple(prev["warnings"] or ()),
        format=str(prev["format"]),
        bytes=nbytes,
        seconds=time.perf_counter() - t0,
        skipped=True,
    )


def _previous(lake: Lake, log_id: str, sha: str, chash: str) -> dict[str, Any] | None:
    df = lake.read("logs", log_id)
    if df.height != 1:
        return None
    row = df.row(0, named=True)
    same = (
        row["sha256"] == sha
        and row["pipeline_version"] == PIPELINE_VERSION
        and row.get("config_hash") == chash
        and row["status"] in ("ok", "partial")
    )
    return row if same else None


def ingest_logs(
    paths: Iterable[str | os.PathLike[str]],
    lake_root: str | os.PathLike[str],
    *,
    topic_map: TopicMap | str | os.PathLike[str] | None = None,
    config: IngestConfig | None = None,
    progress: bool = False,
    keep_going: bool = False,
) -> list[IngestResult]:
    """Ingest several logs, one transaction each. With ``keep_going`` a log that fails gives a
    result with ``status='failed'`` and ``error`` set (nothing written for it) instead of
    raising."""
    tm = (
        load_topic_map(os.fspath(topic_map))
        if isinstance(topic_map, str | os.PathLike)
        else topic_map
    )
    out: list[IngestResult] = []
    for p in paths:
        try:
            out.append(ingest_log(p, lake_root, topic_map=tm, config=config, progress=progress))
        except IngestError as e:
            if not keep_going:
                raise
            out.append(IngestResult("", os.fspath(p), "failed", 0, error=str(e)))
    return out
