"""The inbox: a folder where robot logs are dropped; each is identified by its SHA-256.

A log is a file (MCAP, ROS 1 bag, rosbag2 SQLite) or a rosbag2 folder (``metadata.yaml``
beside its ``.db3``/``.mcap`` files), hashed as ingest hashes it, so the inbox's log id is
the lake's. Drop a log atomically (copy to a dot-name or ``*.part``/``*.tmp``, then rename):
such names are ignored until renamed. Hashes are remembered per (path, size, mtime) in the
state folder, so a large inbox is not re-read on every scheduled run.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from pipelines.flows.errors import InboxError
from pipelines.flows.keys import log_id_of
from pipelines.ingest.detect import hash_files, log_files

__all__ = ["InboxLog", "LOG_SUFFIXES", "scan_inbox"]

#: file suffixes taken as logs (MCAP, ROS 1 bag, ROS 2 sqlite bag)
LOG_SUFFIXES = (".mcap", ".bag", ".db3")
_SKIP_SUFFIXES = (".part", ".tmp", ".partial")


@dataclass(frozen=True)
class InboxLog:
    """One log in the inbox (a file or a rosbag2 folder; ``bytes``: its files' total)."""

    path: str
    sha256: str
    log_id: str
    bytes: int


def _load(cache: Path | None) -> dict[str, list[object]]:
    if cache is None or not cache.exists():
        return {}
    try:
        d = json.loads(cache.read_text())
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def scan_inbox(inbox: str | Path, *, cache: Path | None = None) -> list[InboxLog]:
    """Every log directly in ``inbox`` (files and rosbag2 folders, sorted by name), with its
    SHA-256 and log id."""
    root = Path(inbox)
    if not root.is_dir():
        raise InboxError(f"inbox {root}: no such folder")
    known = _load(cache)
    seen: dict[str, list[object]] = {}
    out: list[InboxLog] = []
    try:
        entries = sorted(root.iterdir())
    except OSError as e:
        raise InboxError(f"inbox {root}: cannot list: {e.strerror}") from None
    for p in entries:
        name = p.name
        if name.startswith(".") or name.endswith(_SKIP_SUFFIXES):
            continue
        if p.is_dir():
            if not (p / "metadata.yaml").is_file():
                continue
        elif not (p.is_file() and name.endswith(LOG_SUFFIXES)):
            continue
        files = log_files(p)
        stats = [f.stat() for f in files]
        size = sum(st.st_size for st in stats)
        mtime = max(st.st_mtime_ns for st in stats)
        ap = str(p.resolve())
        prev = known.get(ap)
        unchanged = prev is not None and prev[0] == size and prev[1] == mtime
        sha = str(prev[2]) if prev is not None and unchanged else hash_files(files)
        seen[ap] = [size, mtime, sha]
        out.append(InboxLog(ap, sha, log_id_of(sha), size))
    if cache is not None and seen != known:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(seen, sort_keys=True))
        os.replace(tmp, cache)
    return out
