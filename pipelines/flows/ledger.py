"""The lake's flow ledger: which stage key produced which item's outputs.

One small JSON document per (stage, item) under the lake's ``_meta/flows/ledger/``, written
after the stage's outputs are published. It lets a task skip work the lake already holds for
the same key even when Prefect's result cache is gone (another state folder or machine), so
the lake stays the source of truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from storage import Lake, LakeError

__all__ = ["LedgerEntry", "lookup", "record"]


@dataclass(frozen=True)
class LedgerEntry:
    """What the lake holds for one stage and item."""

    stage: str
    item: str
    key: str
    summary: dict[str, Any]
    outputs: list[tuple[str, str]]
    finished_at: str


def _name(stage: str, item: str) -> str:
    return f"flows/ledger/{stage}/{item}"


def lookup(lake: Lake, stage: str, item: str) -> LedgerEntry | None:
    """The ledger entry of ``item`` for ``stage``, if every output it names is still there."""
    try:
        d = lake.read_meta(_name(stage, item))
    except LakeError:
        return None
    outputs = [(str(t), str(k)) for t, k in d.get("outputs", [])]
    for table, key in outputs:
        if not lake.has(table, key):
            return None
    return LedgerEntry(
        stage, item, str(d["key"]), dict(d.get("summary", {})), outputs, str(d["finished_at"])
    )


def record(
    lake: Lake,
    stage: str,
    item: str,
    key: str,
    summary: dict[str, Any],
    outputs: list[tuple[str, str]],
) -> None:
    """Write the ledger entry for ``item`` (after its outputs are published)."""
    lake.write_meta(
        _name(stage, item),
        {
            "stage": stage,
            "item": item,
            "key": key,
            "summary": summary,
            "outputs": [list(o) for o in outputs],
            "finished_at": datetime.now(UTC).isoformat(),
        },
    )
