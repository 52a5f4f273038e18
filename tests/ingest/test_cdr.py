"""The compiled CDR layouts read exactly what rosbags' deserialiser reads, and refuse what it
refuses; the sink's Arrow builders give what ``pa.array`` gives, without importing pandas."""

from __future__ import annotations

import subprocess
import sys
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipelines.ingest.cdr import compile_cdr
from pipelines.ingest.columns import array, binary_views, repeat_string
from pipelines.ingest.convert import (
    ActionConverter,
    DepthConverter,
    ImuConverter,
    MagConverter,
    PoseConverter,
    SonarConverter,
)
from pipelines.ingest.decode import make_decoder, make_field_decoder
from pipelines.ingest.stream import ChannelInfo

# A custom type whose strings fall between primitives of every size, so blocks start at
# every residue modulo 8 (the alignment the layouts precompute).
_MIXED = """std_msgs/Header header
bool flag
string name
int64 big
uint8 small
float32[3] vec
string note
int16 short_val
float64 value
byte b
char c
uint16[2] pair
string[2] tags
geometry_msgs/Point[2] points
uint64 last
"""
_ACTION = "std_msgs/Header header\nint8 yaw_class\nint8 pitch_class\nstring source\n"


def _store() -> Typestore:
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(_MIXED, "test_msgs/msg/Mixed"))
    store.register(get_types_from_msg(_ACTION, "nav2goal_msgs/msg/Action"))
    return store


STORE = _store()
TYPES = [
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/FluidPressure",
    "sensor_msgs/msg/Range",
    "sensor_msgs/msg/MagneticField",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav2goal_msgs/msg/Action",
    "test_msgs/msg/Mixed",
]
_INT = {
    "int8": np.int8,
    "int16": np.int16,
    "int32": np.int32,
    "int64": np.int64,
    "uint8": np.uint8,
    "byte": np.int8,
    "char": np.uint8,
    "uint16": np.uint16,
    "uint32": np.uint32,
    "uint64": np.uint64,
}
_ALPHABET = "abcXYZ_/é→0"


def _value(desc: tuple[Any, Any], rng: np.random.Generator) -> Any:
    kind, arg = desc
    if kind == Nodetype.NAME:
        return _message(arg, rng)
    if kind == Nodetype.ARRAY:
        sub, n = arg
        if sub[0] == Nodetype.BASE and sub[1][0] != "string":
            return np.array([_value(sub, rng) for _ in range(n)], dtype=_dtype(sub[1][0]))
        return [_value(sub, rng) for _ in range(n)]
    name = arg[0]
    if name == "string":
        return "".join(rng.choice(list(_ALPHABET), size=int(rng.integers(0, 12))))
    if name == "bool":
        return bool(rng.integers(0, 2))
    if name in ("float32", "float64"):
        v = float(rng.normal() * 10.0 ** int(rng.integers(-3, 6)))
        return float(np.float32(v)) if name == "float32" else v
    info = np.iinfo(_INT[name])
    return int(
        rng.integers(
            info.min, info.max, endpoint=True, dtype=np.int64 if info.min < 0 else np.uint64
        )
    )


def _dtype(name: str) -> Any:
    return {"bool": np.bool_, "float32": np.float32, "float64": np.float64}.get(
        name, _INT.get(name)
    )


def _message(typename: str, rng: np.random.Generator) -> Any:
    fields = STORE.fielddefs[typename][1]
    return STORE.types[typename](**{n: _value(d, rng) for n, d in fields})


def _same(a: Any, b: Any) -> bool:
    """Field-by-field equality of a fast-decoded value and a rosbags one."""
    if isinstance(b, np.ndarray):
        return list(a) == b.tolist()
    if hasattr(b, "__dataclass_fields__"):
        names = [n for n, _ in STORE.fielddefs[b.__msgtype__][1]]  # not the constants
        return list(a._fields) == names and all(_same(getattr(a, n), getattr(b, n)) for n in names)
    if isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _payload(typename: str, seed: int, little: bool = True) -> tuple[bytes, Any]:
    msg = _message(typename, np.random.default_rng(seed))
    return bytes(STORE.serialize_cdr(msg, typename, little_endian=little)), msg


@pytest.mark.parametrize("typename", TYPES)
@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1))
def test_layout_reads_what_rosbags_reads(typename: str, seed: int) -> None:
    layout = compile_cdr(STORE, typename)
    assert layout is not None
    raw, _ = _payload(typename, seed)
    assert _same(layout(raw), STORE.deserialize_cdr(raw, typename))


@pytest.mark.parametrize("typename", TYPES)
@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), data=st.data())
def test_damaged_payloads_are_refused_as_rosbags_refuses_them(
    typename: str, seed: int, data: st.DataObject
) -> None:
    layout = compile_cdr(STORE, typename)
    assert layout is not None
    raw = bytearray(_payload(typename, seed)[0])
    if data.draw(st.booleans(), "cut"):
        raw = raw[: data.draw(st.integers(0, len(raw)), "at")]
    else:
        for _ in range(data.draw(st.integers(1, 4), "flips")):
            i = data.draw(st.integers(2, len(raw) - 1), "i")  # keep the encapsulation kind
            raw[i] = data.draw(st.integers(0, 255), "byte")
    try:
        ref = STORE.deserialize_cdr(bytes(raw), typename)
    except Exception:
        ref = None
    try:
        got = layout(bytes(raw))
    except (ValueError, struct_error):
        got = None
    assert (got is None) == (ref is None)
    if ref is not None:
        assert _same(got, ref)


struct_error = __import__("struct").error


def _channel(typename: str, store: Typestore) -> ChannelInfo:
    """A channel as an MCAP file holds it: the definition with its dependencies."""
    schema = store.generate_msgdef(typename, ros_version=2)[0].encode()
    return ChannelInfo(1, "/t", typename, "cdr", "ros2msg", schema)


CONVERTERS = [
    (ImuConverter, "sensor_msgs/msg/Imu"),
    (DepthConverter, "sensor_msgs/msg/FluidPressure"),
    (SonarConverter, "sensor_msgs/msg/Range"),
    (MagConverter, "sensor_msgs/msg/MagneticField"),
    (PoseConverter, "nav_msgs/msg/Odometry"),
    (PoseConverter, "geometry_msgs/msg/PoseStamped"),
    (PoseConverter, "geometry_msgs/msg/PoseWithCovarianceStamped"),
    (ActionConverter, "nav2goal_msgs/msg/Action"),
]


@pytest.mark.parametrize(("conv", "typename"), CONVERTERS)
@pytest.mark.parametrize("little", [True, False])
def test_field_decoders_match_rosbags(conv: type, typename: str, little: bool) -> None:
    """What a converter's fast path reads (little-endian: the layout; big-endian: rosbags
    through the fallback) equals the same fields of rosbags' message."""
    fields = conv.FIELDS[typename]
    dec = make_field_decoder(_channel(typename, STORE), typename, fields)
    assert dec is not None
    for seed in range(5):
        raw, _ = _payload(typename, seed, little)
        ref = attrgetter(*fields)(STORE.deserialize_cdr(raw, typename))
        assert dec(raw) == ref
        generic = make_decoder(_channel(typename, STORE))
        assert attrgetter(*fields)(generic(raw)) == ref


def test_types_with_sequences_are_left_to_rosbags() -> None:
    for typename in ("sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/Image"):
        assert compile_cdr(STORE, typename) is None
        ch = _channel(typename, STORE)
        assert make_field_decoder(ch, typename, ("header.stamp.sec",)) is None
    # a field the type lacks: no fast path
    ch = _channel("sensor_msgs/msg/Imu", STORE)
    assert make_field_decoder(ch, "sensor_msgs/msg/Imu", ("no.such.field",)) is None


# --- Arrow builders -----------------------------------------------------------------------

_COLUMNS = [
    (st.integers(-(2**63), 2**63 - 1), pa.int64()),
    (st.integers(-128, 127), pa.int8()),
    (st.integers(-(2**31), 2**31 - 1), pa.int32()),
    (st.floats(allow_nan=False), pa.float64()),
    (st.booleans(), pa.bool_()),
    (st.text(max_size=8), pa.string()),
    (st.binary(max_size=8), pa.binary()),
    (st.lists(st.floats(allow_nan=False), max_size=4), pa.list_(pa.float64())),
    (st.lists(st.text(max_size=4), max_size=3), pa.list_(pa.string())),
]


@pytest.mark.parametrize(("values", "typ"), _COLUMNS, ids=[str(t) for _, t in _COLUMNS])
@given(data=st.data())
def test_array_equals_pa_array(values: st.SearchStrategy[Any], typ: pa.DataType, data: Any) -> None:
    vals = data.draw(st.lists(st.one_of(st.none(), values), max_size=20))
    got = array(vals, typ)
    got.validate(full=True)
    assert got.equals(pa.array(vals, type=typ))


def test_binary_views_reference_values_in_place() -> None:
    owner = bytes(range(256)) * 4
    views = [memoryview(owner)[i : i + 100] for i in (0, 7, 500)] + [b"", b"xyz"]
    col = binary_views(views)
    col.validate(full=True)
    assert col.to_pylist() == [bytes(v) for v in views]
    assert repeat_string("abcd", 3).to_pylist() == ["abcd"] * 3


def test_ingest_does_not_import_pandas(sample_mcap: Path, tmp_path: Path) -> None:
    """pyarrow's ``pa.array`` imports pandas (0.3 s) on first use; ingest never calls it."""
    code = (
        "import sys; from pipelines.ingest import ingest_log; "
        f"r = ingest_log({str(sample_mcap)!r}, {str(tmp_path / 'lake')!r}); "
        "assert r.status == 'ok', r; print('pandas' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


class _Tables:
    """A partition writer that keeps what it is given (the sink's side of the protocol)."""

    def __init__(self) -> None:
        self.tables: list[pa.Table] = []

    def write(self, data: pa.Table) -> None:
        self.tables.append(data)


@pytest.mark.parametrize("pinning", [False, True])
def test_sink_keeps_image_views_in_place_unless_they_pin_large_buffers(pinning: bool) -> None:
    """Views of decompressed chunks go into the frames column without a copy, except where
    small images would keep much larger chunks alive (then the column is a compact copy)."""
    from pipelines.ingest.sink import Sink

    writers: dict[str, _Tables] = {}
    sink = Sink("0123456789abcdef", lambda t: writers.setdefault(t, _Tables()), 100, 1 << 30)
    rng = np.random.default_rng(3)
    owners = [rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes() for _ in range(4)]
    size = 100 if pinning else 1 << 19  # 4 MB of chunks held for 800 B, or for 4 MB
    images = [memoryview(o)[k * size : (k + 1) * size] for o in owners for k in range(2)]
    for i, img in enumerate(images):
        sink.add_image(("front", i, i, 8, 8, "jpeg", img), img)
    assert sink.close() == {"frames": len(images)}
    (table,) = writers["frames"].tables
    col = table.column("image")
    assert col.to_pylist() == [bytes(v) for v in images]
    assert table.column("log_id").to_pylist() == ["0123456789abcdef"] * len(images)
    assert col.num_chunks == (1 if pinning else len(images))
