"""ROS bags as message streams: ROS 1 ``.bag`` (rosbags), rosbag2 ``.db3`` and bag folders.

ROS 1 bags are read with rosbags' reader; the definitions embedded per connection go to the
decoder, so one unparsable definition only affects its own topic. rosbag2 SQLite files are read
with Python's sqlite3 opened read-only and immutable: no ``-wal``/``-shm`` sidecar is created
(the data folder may be read-only) and no QoS matching against ``metadata.yaml`` can hide
messages (rosbags yields zero messages from folders whose metadata QoS disagrees with the
file). A bag folder is its storage files in order, each read on its own (MCAP or SQLite).
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml
from rosbags.rosbag1 import Reader as Ros1Reader

from pipelines.ingest.errors import CorruptLogError, NotALogError, UnsupportedFormatError
from pipelines.ingest.mcap_source import McapSource
from pipelines.ingest.stream import ChannelInfo, LogSource, normalize_msgtype

__all__ = ["Ros1BagSource", "Db3Source", "BagFolderSource", "bag_folder_files"]


def _first_line(e: BaseException) -> str:
    s = str(e).strip().splitlines()
    return f"{type(e).__name__}: {s[0]}" if s else type(e).__name__


class Ros1BagSource(LogSource):
    """A ROS 1 bag (format 2.0, any chunk compression) read through rosbags."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path=os.fspath(path), format="ros1bag")
        self.bytes_total = os.path.getsize(self.path)
        self._reader = Ros1Reader(Path(self.path))
        try:
            self._reader.open()
        except Exception as e:  # rosbags raises ReaderError and struct/lz4/bz2 errors
            msg = _first_line(e)
            if "not supported" in msg:
                raise UnsupportedFormatError(f"{self.path}: ROS 1 bag: {msg}") from None
            raise CorruptLogError(
                f"{self.path}: ROS 1 bag cannot be opened ({msg}); a bag cut before its index "
                "needs `rosbag reindex` first"
            ) from None
        self._conns = {c.id: c for c in self._reader.connections}
        self.claimed_messages = sum(c.msgcount for c in self._reader.connections)

    def channels(self) -> dict[int, ChannelInfo]:
        out = {}
        for c in self._reader.connections:
            data = c.msgdef.data.encode() if c.msgdef.data else b""
            out[c.id] = ChannelInfo(c.id, c.topic, c.msgtype, "ros1", "ros1msg", data)
        return out

    def messages(self) -> Iterator[tuple[int, int, bytes | memoryview]]:
        n = 0
        try:
            for conn, t, raw in self._reader.messages():
                n += 1
                if n % 1024 == 0 and self.claimed_messages:
                    self.bytes_done = self.bytes_total * n // self.claimed_messages
                yield conn.id, t, raw
        except Exception as e:
            self.partial = True
            self.warnings.append(f"ROS 1 bag damaged after {n} messages ({_first_line(e)})")
        self.bytes_done = self.bytes_total

    def close(self) -> None:
        with contextlib.suppress(Exception):  # already closed or never opened
            self._reader.close()


class Db3Source(LogSource):
    """A rosbag2 SQLite storage file, opened read-only and immutable (no sidecars)."""

    def __init__(self, path: str | os.PathLike[str], key_base: int = 0) -> None:
        super().__init__(path=os.fspath(path), format="rosbag2-sqlite3")
        self.bytes_total = os.path.getsize(self.path)
        self._base = key_base
        uri = Path(self.path).resolve().as_uri() + "?mode=ro&immutable=1"
        try:
            self._con = sqlite3.connect(uri, uri=True)
            tables = {r[0] for r in self._con.execute("SELECT name FROM sqlite_master")}
            if not {"topics", "messages"} <= tables:
                raise NotALogError(f"{self.path}: SQLite file without rosbag2 tables")
            cols = [r[1] for r in self._con.execute("PRAGMA table_info(topics)")]
            rows = self._con.execute(
                "SELECT id, name, type, serialization_format FROM topics ORDER BY id"
            ).fetchall()
            defs: dict[str, tuple[str, str]] = {}
            if "message_definitions" in tables:
                for typ, enc, text in self._con.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions"
                ):
                    defs[normalize_msgtype(str(typ))] = (str(enc), str(text or ""))
            self.claimed_messages = self._con.execute("SELECT count(*) FROM messages").fetchone()[0]
        except sqlite3.DatabaseError as e:
            raise NotALogError(f"{self.path}: not a readable rosbag2 SQLite file ({e})") from None
        del cols
        self._chans: dict[int, ChannelInfo] = {}
        for tid, name, typ, fmt in rows:
            mt = normalize_msgtype(str(typ))
            enc, text = defs.get(mt, ("", ""))
            schema_enc = {"ros2msg": "ros2msg", "ros2idl": "ros2idl"}.get(enc, "")
            self._chans[key_base + int(tid)] = ChannelInfo(
                key_base + int(tid),
                str(name),
                mt,
                str(fmt or ""),
                schema_enc,
                text.encode() if schema_enc else b"",
            )

    def channels(self) -> dict[int, ChannelInfo]:
        return dict(self._chans)

    def messages(self) -> Iterator[tuple[int, int, bytes | memoryview]]:
        n, base = 0, self._base
        total = self.claimed_messages or 1
        try:
            for tid, t, data in self._con.execute(
                "SELECT topic_id, timestamp, data FROM messages ORDER BY id"
            ):
                n += 1
                if n % 1024 == 0:
                    self.bytes_done = self.bytes_total * min(n, total) // total
                yield base + int(tid), int(t), data
        except sqlite3.DatabaseError as e:
            self.partial = True
            self.warnings.append(f"{self.path}: SQLite damaged after {n} messages ({e})")
        self.bytes_done = self.bytes_total

    def close(self) -> None:
        self._con.close()


def bag_folder_files(folder: Path) -> tuple[list[Path], dict[str, Any]]:
    """Storage files of a rosbag2 folder (from metadata.yaml, else every .mcap/.db3 sorted)."""
    meta: dict[str, Any] = {}
    files: list[Path] = []
    mpath = folder / "metadata.yaml"
    if mpath.is_file():
        try:
            doc = yaml.safe_load(mpath.read_text(encoding="utf-8"))
            info = doc.get("rosbag2_bagfile_information", {}) if isinstance(doc, dict) else {}
            meta = info if isinstance(info, dict) else {}
        except (yaml.YAMLError, OSError, UnicodeDecodeError):
            meta = {}
        for rel in meta.get("relative_file_paths") or []:
            p = folder / str(rel)
            if p.is_file():
                files.append(p)
    if not files:
        files = sorted(p for p in folder.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file())
    return files, meta


class BagFolderSource(LogSource):
    """A rosbag2 folder: its storage files (MCAP or SQLite) read one after another."""

    def __init__(self, folder: str | os.PathLike[str], *, max_record_bytes: int = 1 << 30):
        super().__init__(path=os.fspath(folder), format="rosbag2")
        files, meta = bag_folder_files(Path(self.path))
        if not files:
            raise NotALogError(f"{self.path}: folder has no rosbag2 storage files (.mcap, .db3)")
        self._parts: list[LogSource] = []
        try:
            for i, f in enumerate(files):
                if f.suffix == ".mcap":
                    self._parts.append(McapSource(f, max_record_bytes=max_record_bytes))
                else:
                    self._parts.append(Db3Source(f, key_base=i << 20))
        except BaseException:
            self.close()
            raise
        kinds = {p.format for p in self._parts}
        self.format = "rosbag2-" + ("+".join(sorted(k.replace("rosbag2-", "") for k in kinds)))
        self.bytes_total = sum(p.bytes_total for p in self._parts)
        claimed = meta.get("message_count")
        self.claimed_messages = int(claimed) if isinstance(claimed, int) else None
        if meta:
            self.metadata["rosbag2"] = {
                k: str(v) for k, v in meta.items() if isinstance(v, str | int | float)
            }
        self._chans: dict[int, ChannelInfo] = {}
        for i, p in enumerate(self._parts):
            for k, ch in p.channels().items():
                key = k if isinstance(p, Db3Source) else (i << 20) + k
                self._chans[key] = ChannelInfo(
                    key, ch.topic, ch.msgtype, ch.encoding, ch.schema_encoding, ch.schema
                )

    def channels(self) -> dict[int, ChannelInfo]:
        return dict(self._chans)

    def messages(self) -> Iterator[tuple[int, int, bytes | memoryview]]:
        done = 0
        for i, p in enumerate(self._parts):
            off = 0 if isinstance(p, Db3Source) else i << 20
            for k, t, data in p.messages():
                self.bytes_done = done + p.bytes_done
                yield off + k, t, data
            done += p.bytes_total
            self.warnings += [f"{Path(p.path).name}: {w}" for w in p.warnings]
            self.partial = self.partial or p.partial
            for name, rec in p.metadata.items():
                self.metadata.setdefault(name, rec)
        self.bytes_done = self.bytes_total

    def close(self) -> None:
        for p in getattr(self, "_parts", []):
            p.close()
