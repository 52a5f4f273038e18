"""Pipeline and code versions, recorded in every table and run for lineage."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__all__ = ["PIPELINE_VERSION", "code_version"]

PIPELINE_VERSION = "0.1.0"


@functools.cache
def code_version(stage: str | None = None) -> str:
    """SHA-256 (16 hex) of the source of a stage package (or all of `pipelines` and `storage`).

    Cache keys use it, so editing a stage's code invalidates exactly that stage's results.
    """
    root = Path(__file__).resolve().parent
    dirs = [root / stage] if stage else [root, root.parent / "storage"]
    h = hashlib.sha256(PIPELINE_VERSION.encode())
    for d in dirs:
        files = [d] if d.is_file() else sorted(d.rglob("*.py"))
        for f in files:
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]
