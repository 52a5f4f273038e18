"""The one internal message stream every container is read into.

A source (MCAP file, ROS 1 bag, ROS 2 bag folder) exposes its channels up front and then
yields ``(channel_key, log_time_ns, payload)`` for every message it can read, in file order.
Payloads stay raw bytes: only the topics that are converted are ever decoded.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

__all__ = ["ChannelInfo", "LogSource", "normalize_msgtype"]


def normalize_msgtype(name: str) -> str:
    """'sensor_msgs/Imu' or 'sensor_msgs/msg/Imu' -> 'sensor_msgs/msg/Imu' (others unchanged)."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (MCAP channel, bag connection or rosbag2 topic) of a log.

    ``encoding`` is the message encoding ('cdr', 'ros1', 'json', ...), ``schema_encoding`` the
    definition's ('ros2msg', 'ros2idl', 'ros1msg', 'jsonschema', '' when schemaless).
    """

    key: int
    topic: str
    msgtype: str
    encoding: str
    schema_encoding: str = ""
    schema: bytes = b""


@dataclass
class LogSource:
    """Base of the container readers: state shared by all (see module docstring)."""

    path: str
    format: str = ""
    bytes_total: int = 0
    #: bytes consumed so far (for the progress bar)
    bytes_done: int = 0
    warnings: list[str] = field(default_factory=list)
    #: True when part of the log could not be read (truncation, corrupt chunks)
    partial: bool = False
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    #: message count the container claims (statistics / metadata.yaml), if any
    claimed_messages: int | None = None

    def channels(self) -> dict[int, ChannelInfo]:
        raise NotImplementedError

    def messages(self) -> Iterator[tuple[int, int, bytes | memoryview]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release files and temporary resources."""
