"""Ingest: robot logs (MCAP, ROS 1 bags, rosbag2 folders) into the lake's contract tables."""

from pipelines.ingest.config import IngestConfig, TopicMap, TopicSpec, load_topic_map
from pipelines.ingest.errors import (
    CorruptLogError,
    IngestError,
    MissingTopicError,
    NotALogError,
    TopicMapError,
    TopicTypeError,
    UnsupportedEncodingError,
    UnsupportedFormatError,
)
from pipelines.ingest.ingest import IngestResult, InternalIngestError, ingest_log, ingest_logs

__all__ = [
    "CorruptLogError",
    "IngestConfig",
    "IngestError",
    "IngestResult",
    "InternalIngestError",
    "MissingTopicError",
    "NotALogError",
    "TopicMap",
    "TopicMapError",
    "TopicSpec",
    "TopicTypeError",
    "UnsupportedEncodingError",
    "UnsupportedFormatError",
    "ingest_log",
    "ingest_logs",
    "load_topic_map",
]
