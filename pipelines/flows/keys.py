"""Content keys of stage results: (input content, config, code version) hashed together.

A stage's key for one item is the SHA-256 of its upstream keys, its config's canonical JSON
and :func:`pipelines.version.code_version` of its package, so a changed config or stage code
changes exactly the keys that depend on it. The chain starts at a log's SHA-256 and the lake's
epoch (a random id written once per lake, so a deleted and recreated lake never hits old
caches). The same keys are the Prefect cache keys and the lake's flow ledger entries.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from pipelines.flows import ledger
from pipelines.version import code_version
from storage import Lake, LakeError

__all__ = [
    "config_digest",
    "digest",
    "file_sha256",
    "lake_epoch",
    "log_id_of",
    "stage_key",
    "upstream_key",
]

_EPOCH = "flows/epoch"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, BaseModel):
        return obj.model_dump(mode="json")
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def config_digest(config: Any) -> str:
    """SHA-256 (16 hex) of a config's canonical JSON (pydantic model, dict or None)."""
    blob = json.dumps(_jsonable(config), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def digest(*parts: Any) -> str:
    """SHA-256 (32 hex) of the canonical JSON of ``parts`` (strings, lists, dicts)."""
    blob = json.dumps(_jsonable(list(parts)), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes, streamed."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def log_id_of(sha256: str) -> str:
    """The lake's log id: the first 16 hex digits of the log's SHA-256 (lake contract)."""
    return sha256[:16]


def lake_epoch(lake: Lake) -> str:
    """The lake's epoch id, created on first use (``_meta/flows/epoch.json``)."""
    try:
        return str(lake.read_meta(_EPOCH)["epoch"])
    except LakeError:
        epoch = uuid.uuid4().hex
        lake.write_meta(_EPOCH, {"epoch": epoch})
        return epoch


def stage_key(stage: str, upstream: Any, config: Any, *, code: tuple[str, ...] = ()) -> str:
    """The content key of a stage's result: upstream key(s), config and code version(s)."""
    versions = [code_version(c) for c in (code or (stage,))]
    return digest(stage, upstream, config_digest(config), versions)


def upstream_key(lake: Lake, stage: str, item: str, tables: tuple[str, ...]) -> str:
    """The key of ``item``'s ``stage`` result: its ledger key, else the content hash of the
    tables it wrote (for lakes filled outside the flows)."""
    entry = ledger.lookup(lake, stage, item)
    if entry is not None:
        return entry.key
    return digest("content", [lake.content_hash(t, item) for t in tables])
