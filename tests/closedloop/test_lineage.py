"""Comparing two builds' report.json: `nav2goal experiment compare`."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from pipelines.closedloop.errors import ClosedLoopError
from pipelines.closedloop.lineage import compare_reports, read_report
from pipelines.version import environment

runner = CliRunner()


def _training(tag: str) -> dict[str, Any]:
    return {
        "table_hashes": {"frames": f"f{tag}" * 8, "samples": f"s{tag}" * 8, "splits": "x" * 64},
        "data_hash": f"d{tag}" * 32, "split_id": "ffd1c00c3275a1e1", "code_version": "c397bef8e8cbb0ba",
        "weights_sha256": f"w{tag}" * 32, "environment": environment(),
    }  # fmt: skip


def _agg(reached: float, collisions: float) -> dict[str, Any]:
    return {
        m: {"value": v, "lo": v, "hi": v}
        for m, v in (("reached", reached), ("collisions", collisions))
    }


def _report() -> dict[str, Any]:
    return {
        "environment": json.loads(json.dumps(environment())),
        "lineage": {"bc": _training("b"), "gc_members": [_training("g")]},
        "aggregates": {"gc_clip (e1)": _agg(0.9, 0.1), "direct (e2)": _agg(0.87, 0.13)},
    }


def test_identical_builds_agree_everywhere() -> None:
    rows = compare_reports(_report(), _report())
    assert rows and all(r.same for r in rows)
    items = [r.item for r in rows]
    # data flows one way: the environment, then bc's tables before its weights, then gc, figures
    order = ["environment.python", "bc.table_hashes.samples", "bc.weights_sha256",
             "gc[0].table_hashes.samples", "gc[0].weights_sha256", "gc_clip collisions"]  # fmt: skip
    assert all(o in items for o in order)
    assert [items.index(o) for o in order] == sorted(items.index(o) for o in order)


def test_first_difference_names_the_stage_where_builds_part() -> None:
    a, b = _report(), _report()
    b["lineage"]["gc_members"][0]["weights_sha256"] = "0" * 64  # gc trained otherwise, same data
    b["aggregates"]["gc_clip (e3)"] = b["aggregates"].pop("gc_clip (e1)")
    b["aggregates"]["gc_clip (e3)"]["collisions"]["value"] = 1 / 3
    diff = [r.item for r in compare_reports(a, b) if not r.same]
    assert diff == ["gc[0].weights_sha256", "gc_clip collisions"]

    c = copy.deepcopy(a)
    here = c["environment"]["torch_cpu_capability"]  # another host's kernels:
    c["environment"]["torch_cpu_capability"] = "AVX512" if here != "AVX512" else "AVX2"
    c["lineage"]["bc"]["table_hashes"]["samples"] = "1" * 64
    c["lineage"]["bc"]["environment"] = c["environment"]
    diff = [r.item for r in compare_reports(a, c) if not r.same]
    assert diff[:3] == [
        "environment.torch_cpu_capability",
        "bc.environment",
        "bc.table_hashes.samples",
    ]


def test_read_report_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ClosedLoopError, match="no experiment report"):
        read_report(tmp_path)
    (tmp_path / "report.json").write_text(json.dumps({"aggregates": {}}))
    with pytest.raises(ClosedLoopError, match="has no 'lineage'"):
        read_report(tmp_path)


def test_cli_compare(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for d, doc in ((a, _report()), (b, _report())):
        d.mkdir()
        (d / "report.json").write_text(json.dumps(doc))
    res = runner.invoke(app, ["experiment", "compare", str(a), str(b / "report.json")])
    assert res.exit_code == 0, res.output
    assert "agree on every recorded item" in res.output
    doc = _report()
    doc["lineage"]["bc"]["table_hashes"]["frames"] = "2" * 64
    (b / "report.json").write_text(json.dumps(doc))
    res = runner.invoke(app, ["experiment", "compare", str(a), str(b)], env={"COLUMNS": "200"})
    assert res.exit_code == 0 and "first difference: bc.table_hashes.frames" in res.output
    res = runner.invoke(app, ["experiment", "compare", str(a), str(tmp_path / "none")])
    assert res.exit_code == 1 and "no experiment report" in res.output
