"""Repository layout rules that pytest itself does not check."""

from __future__ import annotations

import importlib.util
from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_test_module_basenames_are_unique() -> None:
    """pytest's default import mode needs unique basenames across test folders."""
    names = Counter(p.name for p in TESTS.rglob("test_*.py"))
    dupes = sorted(n for n, c in names.items() if c > 1)
    assert not dupes, f"test modules with the same basename in different folders: {dupes}"


def test_constraints_pin_the_installed_direct_dependencies() -> None:
    """constraints.txt pins every direct dependency (torch aside) at the version installed, so
    `make setup` on another machine builds the environment the results were measured in."""
    spec = importlib.util.spec_from_file_location(
        "pin", TESTS.parent / "tools" / "pin_constraints.py"
    )
    assert spec is not None and spec.loader is not None
    pin = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pin)
    names = pin.direct_dependencies()
    assert {"numpy", "gtsam", "opencv-python-headless", "ruff"} <= set(names)
    assert "torch" not in names
    text = (TESTS.parent / "constraints.txt").read_text()
    assert text == pin.pins(), "constraints.txt is stale: run `make constraints`"
