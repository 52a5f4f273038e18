"""Errors of the report, each naming the lake, table or output folder at fault."""

from __future__ import annotations

__all__ = ["ReportError"]


class ReportError(Exception):
    """The report cannot be built (no lake, unreadable table, unwritable output folder)."""
