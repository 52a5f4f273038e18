"""Arrow arrays built straight from Python values and NumPy buffers.

``pa.array`` probes every input for pandas objects, which imports pandas (about 0.3 s) on the
first call. These builders assemble the buffers themselves (numbers through NumPy, strings and
binary as one joined data buffer plus offsets, lists as offsets plus a child array), so ingest
never imports pandas; :func:`binary_views` makes an image column that references the payloads
in place (no copy before the Parquet writer's).
Anything they do not cover (an unexpected value type) goes through ``pa.array``, which raises
its usual errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["array", "binary_views", "repeat_string"]

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_TS_UNIT = {
    "s": timedelta(seconds=1),
    "ms": timedelta(milliseconds=1),
    "us": timedelta(microseconds=1),
    "ns": None,
}
_MAX_I32 = (1 << 31) - 1


def _validity(values: Sequence[Any]) -> tuple[pa.Buffer | None, int, list[Any]]:
    """(validity bitmap or None, null count, values with None replaced by a placeholder)."""
    nulls = [v is None for v in values]
    n_null = sum(nulls)
    if not n_null:
        return None, 0, list(values)
    bits = np.packbits(~np.asarray(nulls, dtype=bool), bitorder="little")
    return pa.py_buffer(bits), n_null, list(values)


def _offsets(lengths: list[int], large: bool) -> pa.Buffer:
    off = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=off[1:])
    if not large:
        if off[-1] > _MAX_I32:
            raise OverflowError(f"{off[-1]} bytes do not fit one 32-bit-offset array")
        return pa.py_buffer(off.astype(np.int32))
    return pa.py_buffer(off)


def _numbers(values: Sequence[Any], typ: pa.DataType) -> pa.Array | None:
    validity, n_null, vals = _validity(values)
    if n_null:
        vals = [0 if v is None else v for v in vals]
    if pa.types.is_timestamp(typ):
        unit = _TS_UNIT[typ.unit]
        vals = [_ts_int(v, unit) for v in vals]
        dtype = np.dtype(np.int64)
    else:
        kind = "f" if pa.types.is_floating(typ) else "i" if pa.types.is_signed_integer(typ) else "u"
        dtype = np.dtype(f"{kind}{typ.bit_width // 8}")
    arr = np.asarray(vals)
    if arr.dtype.kind not in ("b", "i", "u", "f") or (
        dtype.kind in ("i", "u") and arr.dtype.kind == "f"
    ):
        return None
    if arr.size and dtype.kind in ("i", "u") and arr.dtype != dtype:
        info = np.iinfo(dtype)
        if arr.min() < info.min or arr.max() > info.max:
            return None  # out of range: pa.array raises the error
    data = np.ascontiguousarray(arr, dtype=dtype)
    return pa.Array.from_buffers(typ, len(data), [validity, pa.py_buffer(data)], n_null)


def _ts_int(v: Any, unit: timedelta | None) -> int:
    if isinstance(v, datetime):
        d = v - _EPOCH if v.tzinfo else v - _EPOCH.replace(tzinfo=None)
        if unit is None:
            return (d // timedelta(microseconds=1)) * 1000
        return d // unit
    return int(v)


def _bools(values: Sequence[Any], typ: pa.DataType) -> pa.Array | None:
    validity, n_null, vals = _validity(values)
    if n_null:
        vals = [False if v is None else v for v in vals]
    arr = np.asarray(vals)
    if arr.dtype.kind != "b":
        return None
    bits = np.packbits(arr, bitorder="little")
    return pa.Array.from_buffers(typ, len(arr), [validity, pa.py_buffer(bits)], n_null)


def _binary(values: Sequence[Any], typ: pa.DataType) -> pa.Array | None:
    validity, n_null, vals = _validity(values)
    text = pa.types.is_string(typ) or pa.types.is_large_string(typ)
    if n_null:
        vals = [("" if text else b"") if v is None else v for v in vals]
    if text:
        if not all(isinstance(v, str) for v in vals):
            return None
        vals = [v.encode("utf-8") for v in vals]
    elif not all(isinstance(v, bytes | bytearray | memoryview) for v in vals):
        return None
    lengths = [len(v) for v in vals]
    data = b"".join(vals)
    if len(data) != sum(lengths):  # a memoryview of items wider than a byte
        vals = [bytes(v) for v in vals]
        lengths = [len(v) for v in vals]
        data = b"".join(vals)
    large = pa.types.is_large_string(typ) or pa.types.is_large_binary(typ)
    offsets = _offsets(lengths, large)
    return pa.Array.from_buffers(typ, len(vals), [validity, offsets, pa.py_buffer(data)], n_null)


def _list(values: Sequence[Any], typ: pa.DataType) -> pa.Array | None:
    validity, n_null, vals = _validity(values)
    items = [() if v is None else v for v in vals]
    lengths = [len(v) for v in items]
    child = array([x for v in items for x in v], typ.value_type)
    offsets = _offsets(lengths, pa.types.is_large_list(typ))
    return pa.Array.from_buffers(typ, len(items), [validity, offsets], n_null, children=[child])


def array(values: Sequence[Any], typ: pa.DataType) -> pa.Array:
    """``values`` (Python scalars, bytes or memoryviews, sequences for lists; None is null) as
    an array of ``typ``, without importing pandas where the values are what ``typ`` expects."""
    out: pa.Array | None = None
    if len(values) == 0:
        out = pa.nulls(0, typ)
    elif pa.types.is_boolean(typ):
        out = _bools(values, typ)
    elif pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_timestamp(typ):
        out = _numbers(values, typ)
    elif (
        pa.types.is_string(typ)
        or pa.types.is_binary(typ)
        or pa.types.is_large_string(typ)
        or pa.types.is_large_binary(typ)
    ):
        out = _binary(values, typ)
    elif pa.types.is_list(typ) or pa.types.is_large_list(typ):
        out = _list(values, typ)
    if out is None:
        out = pa.array(list(values), type=typ)
    return out


def repeat_string(value: str, n: int) -> pa.Array:
    """A string array of ``n`` copies of ``value`` (e.g. the ``log_id`` column)."""
    b = value.encode("utf-8")
    if len(b) * n > _MAX_I32:
        raise OverflowError("string column too large")
    offsets = np.arange(n + 1, dtype=np.int32) * np.int32(len(b))
    return pa.Array.from_buffers(pa.string(), n, [None, pa.py_buffer(offsets), pa.py_buffer(b * n)])


def binary_views(values: Sequence[bytes | memoryview]) -> pa.ChunkedArray:
    """A binary column that references ``values`` in place: one one-row chunk per value, no
    copy (the Parquet writer copies each value once, into its pages). The values' buffers
    stay alive as long as the column does."""
    lengths = np.zeros((len(values), 2), dtype=np.int32)
    chunks = []
    for i, v in enumerate(values):
        buf = pa.py_buffer(v)
        if buf.size > _MAX_I32:
            raise OverflowError(f"a value of {buf.size} bytes does not fit a binary array")
        lengths[i, 1] = buf.size
        off = pa.py_buffer(lengths[i])
        chunks.append(pa.Array.from_buffers(pa.binary(), 1, [None, off, buf]))
    return pa.chunked_array(chunks, pa.binary())
