"""docs/lake.md documents every table and column of storage/schemas.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from storage import TABLES

DOC = (Path(__file__).resolve().parents[1] / "docs" / "lake.md").read_text()


def _section(table: str) -> str:
    """The table's heading and the first column table below it (headings may share one)."""
    m = re.search(rf"^### `{table}`.*?^\| column \|.*?(?=^\s*$)", DOC, re.S | re.M)
    assert m, f"docs/lake.md has no section for table {table!r}"
    return m.group(0)


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_column_documented(table: str) -> None:
    section = _section(table)
    missing = [c for c in TABLES[table].schema.names if f"`{c}`" not in section]
    assert not missing, f"docs/lake.md, table {table!r}: undocumented columns {missing}"
