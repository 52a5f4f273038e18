"""Decoders from raw payloads to message objects with attribute access.

CDR payloads of types without sequences (Imu, FluidPressure, Range, Odometry, ...) are read by
the compiled layouts of :mod:`pipelines.ingest.cdr` (about 3x faster than rosbags), and
CompressedImage by a parser that leaves the image bytes in place. Other CDR and ROS 1 payloads
are deserialised with rosbags' typestore (about twice as fast as mcap_ros2's decoder), with
the types registered from the log's own definitions (so custom
``.msg`` types defined only inside an MCAP schema work); a channel without a definition falls
back to rosbags' built-in ROS 2 (or ROS 1) types. JSON payloads become attribute namespaces.
"""

from __future__ import annotations

import functools
import json
import struct
from collections.abc import Callable, Sequence
from operator import attrgetter
from types import SimpleNamespace
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipelines.ingest.cdr import CdrLayout, compile_cdr
from pipelines.ingest.errors import UnsupportedEncodingError
from pipelines.ingest.stream import ChannelInfo

__all__ = ["Decoder", "make_decoder", "make_field_decoder", "json_namespace"]

Decoder = Callable[[bytes | memoryview], Any]
_SEP = "=" * 80 + "\n"


@functools.cache
def _default_store(ros1: bool) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


@functools.lru_cache(maxsize=256)
def _store_for(schema_encoding: str, msgtype: str, schema: bytes) -> Typestore:
    """A typestore with ``msgtype`` and its dependencies registered from the log's definition."""
    text = schema.decode("utf-8")
    if schema_encoding == "ros2idl":
        typs: dict[str, Any] = {}
        if text.startswith(f"{_SEP}IDL: "):
            for part in text.split(_SEP)[1:]:
                _, idl = part.split("\n", 1)
                typs.update(get_types_from_idl(idl))
        else:
            typs.update(get_types_from_idl(text))
    else:
        typs = dict(get_types_from_msg(text, msgtype))
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    return store


def json_namespace(obj: Any) -> Any:
    """JSON value -> nested SimpleNamespace (dict keys become attributes)."""
    if isinstance(obj, dict):
        return SimpleNamespace(**{str(k): json_namespace(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return [json_namespace(v) for v in obj]
    return obj


def _json_decode(raw: bytes | memoryview) -> Any:
    return json_namespace(json.loads(bytes(raw)))


class _Stamp:
    __slots__ = ("sec", "nanosec")

    def __init__(self, sec: int, nanosec: int) -> None:
        self.sec, self.nanosec = sec, nanosec


class _Header:
    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp: _Stamp, frame_id: str) -> None:
        self.stamp, self.frame_id = stamp, frame_id


class CompressedImageView:
    """A sensor_msgs/CompressedImage whose ``data`` is a view of the payload (no copy)."""

    __slots__ = ("header", "format", "data")

    def __init__(self, header: _Header, fmt: str, data: memoryview) -> None:
        self.header, self.format, self.data = header, fmt, data


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _cdr_string(raw: memoryview, pos: int) -> tuple[str, int]:
    pos = (pos + 3) & ~3
    (n,) = _U32.unpack_from(raw, pos)
    pos += 4
    if n == 0 or pos + n > len(raw):
        raise ValueError("bad CDR string")
    return bytes(raw[pos : pos + n - 1]).decode("utf-8"), pos + n


def compressed_image_cdr(raw: bytes | memoryview) -> CompressedImageView:
    """Parse a little-endian CDR CompressedImage directly; ``data`` views the payload."""
    mv = memoryview(raw)
    if len(mv) < 16 or bytes(mv[:2]) != b"\x00\x01":
        raise ValueError("not little-endian CDR")
    body = mv[4:]
    sec, nsec = _STAMP.unpack_from(body, 0)
    frame_id, pos = _cdr_string(body, 8)
    fmt, pos = _cdr_string(body, pos)
    pos = (pos + 3) & ~3
    (n,) = _U32.unpack_from(body, pos)
    pos += 4
    if pos + n > len(body) or pos + n + 3 < len(body):
        raise ValueError("CDR CompressedImage size mismatch")
    return CompressedImageView(_Header(_Stamp(sec, nsec), frame_id), fmt, body[pos : pos + n])


def _image_fast(slow: Decoder) -> Decoder:
    def dec(raw: bytes | memoryview) -> Any:
        try:
            return compressed_image_cdr(raw)
        except (ValueError, struct.error, UnicodeDecodeError):
            return slow(raw)

    return dec


def make_decoder(ch: ChannelInfo, msgtype: str | None = None) -> Decoder:
    """A decoder for the channel's payloads; ``msgtype`` overrides a schemaless channel's type.

    Raises :class:`UnsupportedEncodingError` naming the topic when the encoding is unknown or
    the definition cannot be parsed.
    """
    dec: Decoder = _make(ch, msgtype or ch.msgtype, None)
    return dec


def make_field_decoder(ch: ChannelInfo, msgtype: str, fields: Sequence[str]) -> Decoder | None:
    """A decoder of just ``fields`` (dotted paths) as a tuple, for a CDR channel whose type
    has a compiled layout with those fields; None otherwise (use :func:`make_decoder`).
    Payloads the layout refuses (big-endian, damaged) go through rosbags."""
    if ch.encoding.lower() != "cdr":
        return None
    dec: Decoder | None = _make(ch, msgtype, tuple(fields))
    return dec


def _make(ch: ChannelInfo, typ: str, fields: tuple[str, ...] | None) -> Any:
    enc = ch.encoding.lower()
    if enc == "json":
        return _json_decode
    if enc not in ("cdr", "ros1"):
        raise UnsupportedEncodingError(
            f"topic {ch.topic!r}: message encoding {ch.encoding!r} is not supported "
            "(supported: cdr, ros1, json)"
        )
    ros1 = enc == "ros1"
    store: Typestore
    if ch.schema and ch.schema_encoding in ("ros2msg", "ros1msg", "ros2idl", ""):
        try:
            store = _store_for(ch.schema_encoding, typ, bytes(ch.schema))
        except Exception as e:  # rosbags raises several types on a bad definition
            raise UnsupportedEncodingError(
                f"topic {ch.topic!r}: cannot parse the {typ!r} definition in the log: "
                f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            ) from None
    elif ch.schema:
        raise UnsupportedEncodingError(
            f"topic {ch.topic!r}: schema encoding {ch.schema_encoding!r} is not supported"
        )
    else:
        store = _default_store(ros1)
    if typ not in store.fielddefs:
        raise UnsupportedEncodingError(
            f"topic {ch.topic!r}: no definition of message type {typ!r} in the log or in "
            "rosbags' built-in types"
        )
    if ros1:
        return functools.partial(store.deserialize_ros1, typename=typ)
    slow: Decoder = functools.partial(store.deserialize_cdr, typename=typ)
    layout = _layout(store, typ)
    if fields is not None:
        getter = layout.getter(fields) if layout is not None else None
        if getter is None:
            return None
        pick = attrgetter(*fields)
        if len(fields) == 1:
            return _with_fallback(getter, lambda raw: (pick(slow(raw)),))
        return _with_fallback(getter, lambda raw: pick(slow(raw)))
    if typ == "sensor_msgs/msg/CompressedImage" and _is_standard(store, typ):
        return _image_fast(slow)
    return slow if layout is None else _with_fallback(layout, slow)


@functools.lru_cache(maxsize=256)
def _layout(store: Typestore, typ: str) -> CdrLayout | None:
    return compile_cdr(store, typ)


def _with_fallback(fast: Decoder, slow: Decoder) -> Decoder:
    """``fast``, or rosbags' decoder where it refuses a payload (big-endian, damaged)."""

    def dec(raw: bytes | memoryview) -> Any:
        try:
            return fast(raw)
        except (ValueError, struct.error):
            return slow(raw)

    return dec


def _is_standard(store: Typestore, typ: str) -> bool:
    """True when the log's definition of ``typ`` is field-for-field the ROS 2 one."""
    ref = _default_store(False).fielddefs.get(typ)
    return ref is not None and store.fielddefs.get(typ) == ref
