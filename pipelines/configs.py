"""Helpers every stage's pydantic config uses: nested overrides and validation errors that
name the field."""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

__all__ = ["deep_merge", "validate"]

M = TypeVar("M", bound=BaseModel)


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` applied recursively (nested tables merge, other values replace)."""
    out = dict(base)
    for k, v in over.items():
        nested = isinstance(v, dict) and isinstance(out.get(k), dict)
        out[k] = deep_merge(out[k], v) if nested else v
    return out


def validate(model: type[M], data: Any, source: str, error: type[Exception]) -> M:
    """``model.model_validate(data)``; a failure raises ``error("<source>: field 'a.b': ...")``."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "(root)"
        raise error(f"{source}: field {field!r}: {err['msg']}") from None
