"""Weights and checkpoints as safetensors: loading never unpickles, so a file from elsewhere
cannot run code. Optimiser state is flattened into tensors plus a JSON document."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor

from pipelines.train.errors import CheckpointError

__all__ = ["save_weights", "load_weights", "save_checkpoint", "load_checkpoint", "read_metadata"]

_META = "nav2goal"


def _load(path: Path) -> tuple[dict[str, Tensor], dict[str, Any]]:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    try:
        tensors = load_file(str(path))
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            raw = (f.metadata() or {}).get(_META, "{}")
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(
            f"{path}: not a safetensors file ({e}); refusing to load it"
        ) from None
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError:
        raise CheckpointError(f"{path}: metadata {_META!r} is not JSON") from None
    return tensors, meta


def read_metadata(path: str | Path) -> dict[str, Any]:
    return _load(Path(path))[1]


def save_weights(path: str | Path, state: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Write a model state dict (contiguous CPU tensors) and a JSON metadata document."""
    tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
    save_file(tensors, str(path), metadata={_META: json.dumps(meta, sort_keys=True)})


def load_weights(path: str | Path) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """Read weights written by :func:`save_weights`; refuses anything but safetensors."""
    return _load(Path(path))


def save_checkpoint(
    path: str | Path,
    model_state: dict[str, Tensor],
    optim_state: dict[str, Any],
    meta: dict[str, Any],
    extra: dict[str, dict[str, Tensor]] | None = None,
) -> None:
    """Model and optimiser state (tensors under ``model.*`` / ``optim.<param>.<key>``), the
    optimiser's param groups and scalars and ``meta`` in the JSON metadata; atomic.

    ``extra`` holds further state dicts by name (e.g. ``{"best": weights}``), stored under
    ``<name>.*`` in the same file so that they and the rest change together.
    """
    tensors = {f"model.{k}": v for k, v in model_state.items()}
    for name, st in (extra or {}).items():
        if name in ("model", "optim") or "." in name:
            raise ValueError(f"extra state name {name!r} is reserved or has a dot")
        tensors.update({f"{name}.{k}": v for k, v in st.items()})
    scalars: dict[str, dict[str, Any]] = {}
    for pid, st in optim_state["state"].items():
        for k, v in st.items():
            if isinstance(v, Tensor):
                tensors[f"optim.{pid}.{k}"] = v
            else:
                scalars.setdefault(str(pid), {})[k] = v
    doc = {**meta, "param_groups": optim_state["param_groups"], "optim_scalars": scalars}
    p = Path(path)
    tmp = p.with_suffix(".tmp")
    save_weights(tmp, tensors, doc)
    tmp.replace(p)


def load_checkpoint(
    path: str | Path,
) -> tuple[dict[str, Tensor], dict[str, Any], dict[str, Any], dict[str, dict[str, Tensor]]]:
    """(model state, optimiser state dict, meta, extra state dicts by name) from
    :func:`save_checkpoint`'s file."""
    tensors, doc = _load(Path(path))
    model: dict[str, Tensor] = {}
    extra: dict[str, dict[str, Tensor]] = {}
    state: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        head, _, rest = k.partition(".")
        if head == "model":
            model[rest] = v
        elif head == "optim":
            pid, name = rest.split(".", 1)
            state.setdefault(int(pid), {})[name] = v
        else:
            extra.setdefault(head, {})[rest] = v
    for pid, sc in doc.pop("optim_scalars", {}).items():
        state.setdefault(int(pid), {}).update(sc)
    optim = {"state": state, "param_groups": doc.pop("param_groups", [])}
    return model, optim, doc, extra
