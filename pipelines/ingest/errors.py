"""Errors of the ingest stage, each naming the log (and topic, offset or field) at fault."""

from __future__ import annotations

__all__ = [
    "IngestError",
    "NotALogError",
    "UnsupportedFormatError",
    "UnsupportedEncodingError",
    "MissingTopicError",
    "TopicTypeError",
    "CorruptLogError",
    "TopicMapError",
]


class IngestError(Exception):
    """Base of every error ingest raises on bad input; the message says what and where."""


class NotALogError(IngestError):
    """The path is not a robot log ingest can read (not MCAP, ROS 1 bag or ROS 2 bag)."""


class UnsupportedFormatError(IngestError):
    """A log container ingest recognises but cannot read (e.g. ROS 1 bag format 1.2)."""


class UnsupportedEncodingError(IngestError):
    """A topic the map names uses a message or schema encoding ingest cannot decode."""


class MissingTopicError(IngestError):
    """A topic the topic map names is not in the log."""


class TopicTypeError(IngestError):
    """A topic the topic map names has a message type its table cannot be converted from."""


class CorruptLogError(IngestError):
    """The log's structure is damaged so badly that nothing can be read from it."""


class TopicMapError(IngestError):
    """The topic map file is unreadable or invalid."""
