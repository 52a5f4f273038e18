"""Errors of the storage layer, each naming the table, partition or column at fault."""

from __future__ import annotations

__all__ = ["LakeError", "SchemaError"]


class LakeError(Exception):
    """A lake operation failed (bad path, bad key, missing document)."""


class SchemaError(LakeError):
    """Data does not match a table's schema."""
