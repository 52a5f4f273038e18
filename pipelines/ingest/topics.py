"""Which topic feeds which table: topic map first, then the simulator's default topics, then
standard types recognised on their own (one candidate per table or camera; several are a
warning naming them, not a guess)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from pipelines.ingest.config import TopicMap
from pipelines.ingest.convert import AUTO_TABLE, TABLE_TYPES, camera_from_topic
from pipelines.ingest.errors import MissingTopicError, TopicTypeError
from pipelines.ingest.stream import ChannelInfo

__all__ = ["Assignment", "DEFAULT_TOPICS", "resolve_topics"]

#: the simulator's topics (lake contract "Sample-log topics"): topic -> (table, camera, type)
DEFAULT_TOPICS: dict[str, tuple[str, str | None, str]] = {
    "/front/image/compressed": ("frames", "front", "sensor_msgs/msg/CompressedImage"),
    "/down/image/compressed": ("frames", "down", "sensor_msgs/msg/CompressedImage"),
    "/front/camera_info": ("cameras", "front", "sensor_msgs/msg/CameraInfo"),
    "/down/camera_info": ("cameras", "down", "sensor_msgs/msg/CameraInfo"),
    "/imu/data": ("imu", None, "sensor_msgs/msg/Imu"),
    "/pressure": ("depth", None, "sensor_msgs/msg/FluidPressure"),
    "/sonar/range": ("sonar", None, "sensor_msgs/msg/Range"),
    "/mag": ("mag", None, "sensor_msgs/msg/MagneticField"),
    "/cmd/action": ("actions", None, "nav2goal_msgs/msg/Action"),
    "/onboard/odom": ("onboard_odom", None, "nav_msgs/msg/Odometry"),
    "/ground_truth/pose": ("ground_truth", None, "geometry_msgs/msg/PoseStamped"),
}
_PER_CAMERA = ("frames", "cameras")


@dataclass(frozen=True)
class Assignment:
    """Topic -> table (and camera), with the message type used to decode it."""

    topic: str
    table: str
    msgtype: str
    camera: str | None = None
    accel_units: str = "auto"
    explicit: bool = False  # named by the topic map


def _slot(table: str, camera: str | None) -> tuple[str, str | None]:
    return (table, camera if table in _PER_CAMERA else None)


def resolve_topics(
    channels: dict[int, ChannelInfo], topic_map: TopicMap | None, auto: bool = True
) -> tuple[dict[str, Assignment], list[str]]:
    """Assignments per topic and warnings (ambiguous candidates, topics not converted).

    Raises :class:`MissingTopicError` for mapped topics absent from the log and
    :class:`TopicTypeError` for mapped topics whose type the table cannot take.
    """
    types: dict[str, str] = {}
    for ch in channels.values():
        if ch.topic not in types or (not types[ch.topic] and ch.msgtype):
            types[ch.topic] = ch.msgtype
    out: dict[str, Assignment] = {}
    taken: set[tuple[str, str | None]] = set()
    skip: set[str] = set()
    warnings: list[str] = []
    if topic_map is not None:
        missing = sorted(t for t in topic_map.topics if t not in types)
        if missing:
            have = ", ".join(sorted(types)) or "none"
            raise MissingTopicError(
                f"topic map names topic(s) {missing} that the log does not have (it has: {have})"
            )
        for topic, spec in topic_map.topics.items():
            if spec.table == "skip":
                skip.add(topic)
                continue
            typ = spec.type or types[topic]
            if typ not in TABLE_TYPES[spec.table]:
                raise TopicTypeError(
                    f"topic {topic!r} has type {typ or '(schemaless)'!r}; table "
                    f"{spec.table!r} takes {sorted(TABLE_TYPES[spec.table])}"
                )
            cam = spec.camera or camera_from_topic(topic) if spec.table in _PER_CAMERA else None
            out[topic] = Assignment(topic, spec.table, typ, cam, spec.accel_units or "auto", True)
            taken.add(_slot(spec.table, cam))
    for topic, (table, cam, typ) in DEFAULT_TOPICS.items():
        if topic in out or topic in skip or types.get(topic) != typ:
            continue
        if _slot(table, cam) in taken:
            continue
        out[topic] = Assignment(topic, table, typ, cam)
        taken.add(_slot(table, cam))
    if auto:
        cands: dict[tuple[str, str | None], list[str]] = defaultdict(list)
        for topic, typ in sorted(types.items()):
            if topic in out or topic in skip or typ not in AUTO_TABLE:
                continue
            table = AUTO_TABLE[typ]
            cam = camera_from_topic(topic) if table in _PER_CAMERA else None
            if _slot(table, cam) not in taken:
                cands[_slot(table, cam)].append(topic)
        for (table, cam), topics in sorted(
            cands.items(), key=lambda kv: (kv[0][0], kv[0][1] or "")
        ):
            if len(topics) == 1:
                out[topics[0]] = Assignment(topics[0], table, types[topics[0]], cam)
            else:
                what = f"table {table!r}" + (f" camera {cam!r}" if cam else "")
                warnings.append(
                    f"several candidate topics for {what}: {', '.join(topics)}; none converted "
                    "(name one in a topic map)"
                )
    for topic in sorted(types):
        if topic not in out:
            why = "skipped by the topic map" if topic in skip else "not converted"
            warnings.append(f"topic {topic!r} ({types[topic] or 'schemaless'}): {why}")
    return out, warnings
