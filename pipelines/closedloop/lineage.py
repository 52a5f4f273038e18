"""Compare two builds of an experiment (their ``report.json``) stage by stage.

Each build records, for bc and every gc member, what the training read and made (the frames,
samples, splits and goals tables' content hashes, the weights' SHA-256, the code version) and
the numeric environment (package versions, CPU, torch's kernels); the report adds the
environment of the evaluating process. :func:`compare_reports` lines these up so that the first
row that differs names where two builds of one seed parted: the environment, the data of a
phase, or only the training.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.closedloop.errors import ClosedLoopError

__all__ = ["LineageRow", "compare_reports", "read_report"]

#: per-training lineage fields, in the order the data flows
_TRAINING_FIELDS = ("table_hashes", "data_hash", "split_id", "code_version", "weights_sha256")
#: evaluation figures shown beside the lineage (aggregate name prefix, measure)
_FIGURES = (("gc_clip", "reached"), ("gc_clip", "collisions"), ("gc", "reached"),
            ("gc", "collisions"), ("direct", "reached"), ("direct", "collisions"))  # fmt: skip


@dataclass(frozen=True)
class LineageRow:
    """One compared item: ``a`` and ``b`` as short text, ``same`` when they are equal."""

    item: str
    a: str
    b: str
    same: bool


def read_report(path: str | Path) -> dict[str, Any]:
    """An experiment's ``report.json`` (``path`` is the file or the experiment's out folder)."""
    p = Path(path)
    if p.is_dir():
        p = p / "report.json"
    if not p.exists():
        raise ClosedLoopError(f"{p}: no experiment report (run `nav2goal experiment paper`)")
    doc: dict[str, Any] = json.loads(p.read_text())
    if "lineage" not in doc:
        raise ClosedLoopError(f"{p}: report has no 'lineage' (written by an older nav2goal)")
    return doc


def _short(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, str) and len(v) > 16:
        return v[:12]
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v) if not isinstance(v, dict | list) else json.dumps(v, sort_keys=True)


def _flat(prefix: str, d: Any) -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"prefix.a.b": 1}`` (lists kept whole)."""
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k in sorted(d):
        out.update(_flat(f"{prefix}.{k}", d[k]))
    return out


def _rows(a: dict[str, Any], b: dict[str, Any]) -> list[LineageRow]:
    keys = list(a) + [k for k in b if k not in a]
    return [LineageRow(k, _short(a.get(k)), _short(b.get(k)), a.get(k) == b.get(k)) for k in keys]


def _figure(doc: dict[str, Any], name: str, measure: str) -> float | None:
    for k, agg in doc.get("aggregates", {}).items():
        if k.split(" (")[0] == name:
            return float(agg[measure]["value"])
    return None


def compare_reports(a: dict[str, Any], b: dict[str, Any]) -> list[LineageRow]:
    """Rows comparing two reports: the evaluating environment, then bc's and each gc member's
    lineage (tables before weights, as the data flows), then the headline figures."""
    rows = _rows(
        _flat("environment", a.get("environment")), _flat("environment", b.get("environment"))
    )
    la, lb = a["lineage"], b["lineage"]
    trainings = [("bc", la.get("bc", {}), lb.get("bc", {}))]
    ga, gb = la.get("gc_members", []), lb.get("gc_members", [])
    trainings += [(f"gc[{i}]", *p) for i, p in enumerate(zip(ga, gb, strict=False))]
    for name, ta, tb in trainings:
        env_a, env_b = ta.get("environment"), tb.get("environment")
        shown = ("recorded" if env_a else "-", "recorded" if env_b else "-")
        rows.append(LineageRow(f"{name}.environment", *shown, env_a == env_b))
        for f in _TRAINING_FIELDS:
            rows += _rows(_flat(f"{name}.{f}", ta.get(f)), _flat(f"{name}.{f}", tb.get(f)))
    if len(ga) != len(gb):
        rows.append(LineageRow("gc members", str(len(ga)), str(len(gb)), False))
    for name, measure in _FIGURES:
        fa, fb = _figure(a, name, measure), _figure(b, name, measure)
        if fa is not None or fb is not None:
            rows.append(LineageRow(f"{name} {measure}", _short(fa), _short(fb), fa == fb))
    return rows
