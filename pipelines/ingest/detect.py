"""Recognise a log container by its bytes and open it; the log's identity (content hash)."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

from pipelines.ingest.bag_source import BagFolderSource, Db3Source, Ros1BagSource, bag_folder_files
from pipelines.ingest.errors import NotALogError, UnsupportedFormatError
from pipelines.ingest.mcap_source import MCAP_MAGIC, McapSource
from pipelines.ingest.stream import LogSource

__all__ = ["open_log", "log_files", "hash_files", "log_id_of"]

_ROSBAG = b"#ROSBAG V"
_SQLITE = b"SQLite format 3\x00"


def log_files(path: Path) -> list[Path]:
    """The files whose bytes make up the log (a bag folder: its files, sorted by name)."""
    if path.is_dir():
        files, _ = bag_folder_files(path)
        meta = path / "metadata.yaml"
        if meta.is_file():
            files.append(meta)
        return sorted(files, key=lambda p: p.name)
    return [path]


def hash_files(files: list[Path], progress: Callable[[int], None] | None = None) -> str:
    """SHA-256 (hex) over the bytes of ``files`` in order (names of folder members included)."""
    h = hashlib.sha256()
    multi = len(files) > 1
    buf = memoryview(bytearray(16 << 20))  # reused: no fresh pages per block
    for f in files:
        if multi:
            h.update(f.name.encode() + b"\0")
        with open(f, "rb", buffering=0) as fh:
            while n := fh.readinto(buf):
                h.update(buf[:n])
                if progress:
                    progress(n)
    return h.hexdigest()


def log_id_of(sha256: str) -> str:
    return sha256[:16]


def open_log(path: str | os.PathLike[str], *, max_record_bytes: int = 1 << 30) -> LogSource:
    """Open an MCAP file, ROS 1 bag, rosbag2 SQLite file or rosbag2 folder as a message stream.

    Raises :class:`NotALogError` for anything else (naming the path and what it looks like).
    """
    p = Path(path)
    if not p.exists():
        raise NotALogError(f"{p}: no such file or folder")
    if p.is_dir():
        return BagFolderSource(p, max_record_bytes=max_record_bytes)
    if p.name == "metadata.yaml":
        return BagFolderSource(p.parent, max_record_bytes=max_record_bytes)
    if not p.is_file():
        raise NotALogError(f"{p}: not a regular file")
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise NotALogError(f"{p}: cannot read ({e.strerror})") from None
    if not head:
        raise NotALogError(f"{p}: empty file")
    if head.startswith(MCAP_MAGIC):
        return McapSource(p, max_record_bytes=max_record_bytes)
    if head.startswith(_ROSBAG):
        if not head.startswith(_ROSBAG + b"2.0"):
            raise UnsupportedFormatError(
                f"{p}: ROS 1 bag format {head[9:12].decode('ascii', 'replace')!r} is not "
                "supported (only 2.0)"
            )
        return Ros1BagSource(p)
    if head.startswith(_SQLITE):
        return Db3Source(p)
    raise NotALogError(
        f"{p}: not a robot log (expected MCAP, ROS 1 bag, rosbag2 .db3 or a bag folder; "
        f"starts with {head[:8]!r})"
    )
