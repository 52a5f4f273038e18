"""Errors of the relabel stage, each naming the log, file, column or field at fault."""

from __future__ import annotations

__all__ = ["RelabelError", "LabelFileError", "InputError"]


class RelabelError(Exception):
    """Relabelling failed; the message names what is wrong and where."""


class LabelFileError(RelabelError):
    """A human label file is unreadable or malformed (names the file, column, row)."""


class InputError(RelabelError):
    """Input arrays or lake tables do not satisfy the stage's preconditions."""
