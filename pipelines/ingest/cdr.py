"""Fast CDR decoders for message types without sequences (Imu, FluidPressure, Range, ...).

Such a type is a fixed run of primitives broken only by strings (the header's ``frame_id``,
Odometry's ``child_frame_id``). Its layout is compiled once from the typestore's field
definitions into steps: a string, or a block of primitives read with one
``struct.unpack_from``. CDR aligns each primitive to its size (at most 8) relative to the
start of the payload after the 4-byte encapsulation header, so a block's padding depends only
on where it starts modulo 8; the struct of each start residue is built on first use.

Decoded messages are namedtuples with the type's field names (fixed arrays are tuples), so
converters read them like rosbags' objects; :meth:`CdrLayout.getter` reads just the fields a
converter needs, as a flat tuple, without building messages. The checks of rosbags'
deserialiser apply (string length and terminator, UTF-8, at most 3 trailing bytes); types
with sequences, ``float128`` or wide strings are not compiled (rosbags decodes them). Only
little-endian payloads are read here; callers fall back to rosbags for the rest.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import Any

from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

__all__ = ["CdrLayout", "compile_cdr"]

#: struct code and size (= CDR alignment) of each primitive, as rosbags reads them
_PRIM: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("b", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
_U32 = struct.Struct("<I")
_STR = None  # step marker: a CDR string


class _Unsupported(Exception):
    pass


class _Block:
    """Consecutive primitives; ``at(r)`` is the struct and size for a start at ``r`` mod 8."""

    __slots__ = ("sizes", "codes", "by_residue")

    def __init__(self) -> None:
        self.sizes: list[int] = []
        self.codes: list[str] = []
        self.by_residue: list[tuple[struct.Struct, int] | None] = [None] * 8

    def at(self, r: int) -> tuple[struct.Struct, int]:
        got = self.by_residue[r]
        if got is None:
            fmt, pos = ["<"], r
            for code, size in zip(self.codes, self.sizes, strict=True):
                pad = -pos % size
                fmt.append("x" * pad + code)
                pos += pad + size
            got = self.by_residue[r] = (struct.Struct("".join(fmt)), pos - r)
        return got


class _Compiler:
    def __init__(self, store: Typestore) -> None:
        self.store = store
        self.steps: list[_Block | None] = []
        self.n_values = 0
        #: dotted field path ('header.stamp.sec', 'orientation_covariance.3') -> value index
        self.paths: dict[str, int] = {}
        self.classes: dict[str, str] = {}
        self.ns: dict[str, Any] = {}

    def _prim(self, name: str) -> None:
        if name not in _PRIM:
            raise _Unsupported(name)
        if not self.steps or self.steps[-1] is _STR:
            self.steps.append(_Block())
        block = self.steps[-1]
        assert block is not None
        code, size = _PRIM[name]
        block.codes.append(code)
        block.sizes.append(size)

    def _string(self) -> None:
        self.steps.append(_STR)

    def field(self, desc: tuple[Any, Any], path: str) -> str:
        """Emit the steps of one field (dotted ``path``); returns the expression that
        assembles its value from the flat values ``v``."""
        kind, arg = desc
        if kind == Nodetype.BASE:
            name = arg[0]
            if name == "string":
                self._string()
            else:
                self._prim(name)
            i = self.n_values
            self.paths[path] = i
            self.n_values += 1
            return f"v[{i}]"
        if kind == Nodetype.NAME:
            return self.message(arg, path)
        if kind == Nodetype.ARRAY:
            sub, length = arg
            if sub[0] == Nodetype.BASE and sub[1][0] != "string":
                start = self.n_values
                for i in range(length):
                    self.field(sub, f"{path}.{i}")
                return f"v[{start}:{self.n_values}]"
            items = "".join(self.field(sub, f"{path}.{i}") + ", " for i in range(length))
            return f"({items})"
        raise _Unsupported(str(kind))  # sequences: variable length

    def message(self, typename: str, path: str = "") -> str:
        fields = self.store.fielddefs[typename][1]
        key = self.classes.get(typename)
        if key is None:
            try:
                name = typename.rsplit("/", 1)[-1]
                cls = namedtuple(name, [n for n, _ in fields])  # type: ignore[misc]  # noqa: PYI024
            except ValueError as e:  # a field name Python cannot take
                raise _Unsupported(str(e)) from None
            key = self.classes[typename] = f"C{len(self.ns)}"
            self.ns[key] = cls
        start = self.n_values
        parts = [self.field(d, f"{path}.{n}" if path else n) for n, d in fields]
        if all(p == f"v[{start + i}]" for i, p in enumerate(parts)):
            return f"tn({key}, v[{start}:{self.n_values}])"  # primitives only: one slice
        return f"tn({key}, (" + "".join(p + ", " for p in parts) + "))"


class CdrLayout:
    """A compiled little-endian CDR decoder of one message type (see module docstring)."""

    def __init__(
        self,
        typename: str,
        steps: list[_Block | None],
        assemble: Callable[[tuple[Any, ...]], Any],
        paths: dict[str, int],
    ):
        self.typename = typename
        self._steps = tuple(steps)
        self._assemble = assemble
        self.paths = paths

    def __call__(self, raw: bytes | memoryview) -> Any:
        """Decode one payload (with its encapsulation header); ValueError/struct.error if bad."""
        return self._assemble(self.values(raw))

    def getter(
        self, paths: Sequence[str]
    ) -> Callable[[bytes | memoryview], tuple[Any, ...]] | None:
        """A decoder of just the fields at ``paths`` (dotted, as in ``paths``), as a tuple in
        that order: no message objects built. None where the type lacks one of them."""
        try:
            idx = [self.paths[p] for p in paths]
        except KeyError:
            return None
        values = self.values
        if len(idx) == 1:
            (i,) = idx
            return lambda raw: (values(raw)[i],)
        pick = itemgetter(*idx)
        return lambda raw: pick(values(raw))

    def values(self, raw: bytes | memoryview) -> tuple[Any, ...]:
        """Every primitive and string of one payload, flat, in wire order."""
        mv = memoryview(raw)
        n = len(mv) - 4  # bytes after the encapsulation header; offsets below are from there
        if n < 0 or mv[0] != 0 or mv[1] != 1:
            raise ValueError("not little-endian CDR")
        vals: list[Any] = []
        pos = 0
        for step in self._steps:
            if step is None:
                pos = (pos + 3) & ~3
                (size,) = _U32.unpack_from(mv, pos + 4)
                end = pos + 4 + size
                if size < 1 or end > n or mv[end + 3] != 0:
                    raise ValueError(f"invalid CDR string of length {size} at offset {pos}")
                vals.append(str(mv[pos + 8 : end + 3], "utf-8"))
                pos = end
            else:
                s, size = step.by_residue[pos & 7] or step.at(pos & 7)
                vals += s.unpack_from(mv, pos + 4)
                pos += size
        if pos + 3 < n:
            raise ValueError(f"{n - pos} bytes after the end of a {self.typename} message")
        return tuple(vals)


def compile_cdr(store: Typestore, typename: str) -> CdrLayout | None:
    """The fast decoder of ``typename`` in ``store``, or None where its layout is variable."""
    c = _Compiler(store)
    try:
        expr = c.message(typename)
    except (_Unsupported, KeyError):
        return None
    # ``expr`` holds only generated class names (C0, C1, ...), ``tn``, ``v`` and integers.
    # ``tuple.__new__`` builds the namedtuples without their Python-level constructors.
    env = {"__builtins__": {}, "tn": tuple.__new__, **c.ns}
    assemble = eval(f"lambda v: {expr}", env)  # noqa: S307
    return CdrLayout(typename, c.steps, assemble, c.paths)
