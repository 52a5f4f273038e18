"""Where the flows find each stage: entry points resolved lazily by module and name.

Stages never import each other and the flows hold no stage logic: they call these entry
points with lake paths, ids and configs. Resolving lazily keeps ``import pipelines.flows``
cheap and gives one clear error when a stage is not installed.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipelines.flows.errors import StageUnavailableError

__all__ = ["ENTRY_POINTS", "entry", "summary_dict", "has_stage"]

#: stage -> (modules tried in order, function): the package first, then its module
ENTRY_POINTS: dict[str, tuple[tuple[str, ...], str]] = {
    "sim": (("pipelines.sim", "pipelines.sim.logwriter"), "simulate_log"),
    "ingest": (("pipelines.ingest",), "ingest_log"),
    "odometry": (("pipelines.odometry", "pipelines.odometry.run"), "run_odometry"),
    "relabel": (("pipelines.relabel",), "run_relabel"),
    "train": (("pipelines.train", "pipelines.train.run"), "run_train"),
    "evaluate": (("pipelines.train", "pipelines.train.evaluate"), "evaluate_run"),
}


def entry(stage: str, name: str | None = None) -> Callable[..., Any]:
    """The stage's entry point (or another public name of its package)."""
    modules, fn = ENTRY_POINTS[stage]
    fn = name or fn
    why: list[str] = []
    for module in modules:
        try:
            mod = importlib.import_module(module)
        except ImportError as e:
            why.append(f"cannot import {module}: {e}")
            continue
        obj = getattr(mod, fn, None)
        if callable(obj):
            return obj  # type: ignore[no-any-return]
        why.append(f"{module} has no {fn!r}")
    raise StageUnavailableError(f"stage {stage!r}: {'; '.join(why)}")


def has_stage(stage: str) -> bool:
    """Whether the stage's entry point can be imported."""
    try:
        entry(stage)
    except StageUnavailableError:
        return False
    return True


def _plain(v: Any) -> Any:
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if hasattr(v, "model_dump"):
        return v.model_dump(mode="json")
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple | set | frozenset):
        return [_plain(x) for x in v]
    if isinstance(v, str | int | float | bool) or v is None:
        return v
    if hasattr(v, "item"):  # numpy scalars
        return v.item()
    return str(v)


def summary_dict(summary: Any) -> dict[str, Any]:
    """A stage summary (dataclass or model) as a JSON-able dict."""
    d = _plain(summary)
    return d if isinstance(d, dict) else {"value": d}
