"""Repository layout rules that pytest itself does not check."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_test_module_basenames_are_unique() -> None:
    """pytest's default import mode needs unique basenames across test folders."""
    names = Counter(p.name for p in TESTS.rglob("test_*.py"))
    dupes = sorted(n for n, c in names.items() if c > 1)
    assert not dupes, f"test modules with the same basename in different folders: {dupes}"
