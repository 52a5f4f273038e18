"""Write constraints.txt: pyproject.toml's direct dependencies pinned at the versions installed
in the running interpreter (``make constraints``; ``tests/test_layout.py`` checks the two agree).
torch is left to the Makefile's TORCH."""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEADER = """\
# The versions `make setup` installs (pip -c): the direct dependencies of pyproject.toml,
# pinned so that every machine builds the same environment; the stages' floating-point
# results, and so a seed's experiment bit for bit, depend on them (docs/experiment.md).
# torch is chosen by the Makefile's TORCH. Regenerate with `make constraints`.
"""


def direct_dependencies() -> list[str]:
    """Distribution names of pyproject.toml's dependencies and dev extras, torch left out."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = project["dependencies"] + project["optional-dependencies"]["dev"]
    names = {m.group(0) for r in reqs if (m := re.match(r"[A-Za-z0-9_.\-]+", r))}
    return sorted((n for n in names if n.lower() != "torch"), key=str.lower)


def pins() -> str:
    """The text of constraints.txt for the installed versions."""
    return HEADER + "".join(f"{n}=={metadata.version(n)}\n" for n in direct_dependencies())


if __name__ == "__main__":
    (ROOT / "constraints.txt").write_text(pins())
    sys.stdout.write(pins())
