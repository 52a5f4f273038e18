"""Robust MCAP reading: every valid variant, and damaged files read as far as they go.

The summary (read with mcap's record parsers) gives the channels up front; without a usable
summary a first pass collects them. Messages are then streamed in file order with a framing
loop that checks every length against the bytes that exist before reading (untrusted input),
so truncated files yield every complete message before the cut (also inside a cut chunk), a
chunk whose CRC does not match is skipped with a warning naming its offset, and padding,
attachments, indexes and unknown records are skipped. mcap's own ``StreamReader`` stops at
the first bad chunk and its indexed reader needs an intact summary, hence this loop.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from typing import Any, BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema, Statistics

from pipelines.ingest.errors import NotALogError
from pipelines.ingest.stream import ChannelInfo, LogSource, normalize_msgtype

__all__ = ["McapSource", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_HDR = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQII")
_FOOTER_LEN = 9 + 20
#: a chunk claiming to inflate more than this many times its compressed size is corrupt
_MAX_RATIO = 4096
_SKIP = frozenset(
    {
        Opcode.MESSAGE_INDEX,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT,
        Opcode.ATTACHMENT_INDEX,
        Opcode.METADATA_INDEX,
        Opcode.STATISTICS,
        Opcode.SUMMARY_OFFSET,
    }
)

Msg = tuple[int, int, memoryview]
#: events of the framing loop: (kind, offset, ...)
_EV_CHUNK, _EV_MESSAGE, _EV_META, _EV_HEADER, _EV_CUT, _EV_TOO_BIG, _EV_END = range(7)


class _Corrupt(Exception):
    pass


def _decompress(compression: str, data: memoryview, size: int, complete: bool) -> memoryview:
    """Inflate a chunk's records (at most ``size`` bytes); a cut chunk inflates what it can."""
    if compression == "":
        return memoryview(bytes(data[:size]))
    if compression == "zstd":
        if complete:
            with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as r:
                return memoryview(r.read(size))
        # partial input: decompress what the blocks before the cut hold
        out = bytearray()
        obj = zstandard.ZstdDecompressor().decompressobj()
        step = 1 << 16
        for i in range(0, len(data), step):
            try:
                out += obj.decompress(data[i : i + step])
            except zstandard.ZstdError:
                break
            if len(out) >= size:
                break
        return memoryview(bytes(out[:size]))
    if compression == "lz4":
        d = lz4.frame.LZ4FrameDecompressor()
        try:
            return memoryview(d.decompress(data, max_length=size))
        except RuntimeError:
            if complete:
                raise
            return memoryview(b"")
    raise _Corrupt(f"unsupported chunk compression {compression!r}")


class McapSource(LogSource):
    """An MCAP file as a message stream (see the module docstring)."""

    def __init__(
        self, path: str | os.PathLike[str] | BinaryIO, *, max_record_bytes: int = 1 << 30
    ) -> None:
        """``path``: a file path, or a seekable binary file object (e.g. an fsspec file)."""
        if isinstance(path, str | os.PathLike):
            super().__init__(path=os.fspath(path), format="mcap")
            self._f: BinaryIO = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        else:
            super().__init__(path=str(getattr(path, "name", "<stream>")), format="mcap")
            self._f = path
        self._max = max_record_bytes
        self._rbuf = bytearray()
        self.bytes_total = self._f.seek(0, io.SEEK_END)
        self._f.seek(0)
        if self._f.read(8) != MCAP_MAGIC:
            self._f.close()
            raise NotALogError(f"{self.path}: not an MCAP file (bad magic)")
        self._schemas: dict[int, Schema] = {}
        self._chans: dict[int, ChannelInfo] = {}
        self.profile = ""
        self.footer_ok = False
        self._read_summary()
        if not self._chans:
            # no usable summary: a first pass collects the channels (messages not decoded)
            for _ in self._walk(scan=True):
                pass
            self.warnings.clear()
            self.partial = False
            self.metadata.clear()

    # --- public -------------------------------------------------------------------------
    def channels(self) -> dict[int, ChannelInfo]:
        return dict(self._chans)

    def messages(self) -> Iterator[Msg]:
        yield from self._walk(scan=False)
        if not self.footer_ok and not self.partial:
            self._cut(self.bytes_total, "the footer is missing or damaged")

    def close(self) -> None:
        self._f.close()

    # --- summary ------------------------------------------------------------------------
    def _read_summary(self) -> None:
        size = self.bytes_total
        if size < 8 + _FOOTER_LEN + 8:
            return
        self._f.seek(size - _FOOTER_LEN - 8)
        tail = self._f.read(_FOOTER_LEN + 8)
        if tail[-8:] != MCAP_MAGIC:
            return
        op, length = _HDR.unpack_from(tail, 0)
        if op != Opcode.FOOTER or length != 20:
            return
        self.footer_ok = True
        summary_start = struct.unpack_from("<Q", tail, 9)[0]
        end = size - _FOOTER_LEN - 8
        if summary_start == 0 or not 8 <= summary_start < end or end - summary_start > self._max:
            return
        self._f.seek(summary_start)
        buf = memoryview(self._f.read(end - summary_start))
        try:
            for op, _pos, body in self._records(buf):
                if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._meta_record(op, body, summary_start)
                elif op == Opcode.STATISTICS:
                    stats = Statistics.read(ReadDataStream(io.BytesIO(body)))
                    self.claimed_messages = stats.message_count
        except Exception:  # a damaged summary: fall back to streaming
            self._chans.clear()
            self._schemas.clear()
            self.claimed_messages = None

    # --- records ------------------------------------------------------------------------
    @staticmethod
    def _records(buf: memoryview) -> Iterator[tuple[int, int, memoryview]]:
        pos, n = 0, len(buf)
        while pos + 9 <= n:
            op, length = _HDR.unpack_from(buf, pos)
            end = pos + 9 + length
            if end > n:
                raise _Corrupt(f"record at {pos} overruns its container")
            yield op, pos, buf[pos + 9 : end]
            pos = end

    def _meta_record(self, op: int, body: memoryview, offset: int) -> None:
        """Schema, Channel or Metadata record; a damaged one is skipped with a warning."""
        try:
            stream = ReadDataStream(io.BytesIO(body))
            if op == Opcode.SCHEMA:
                s = Schema.read(stream)
                if s.id != 0:
                    self._schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = Channel.read(stream)
                self._add_channel(c)
            elif op == Opcode.METADATA:
                m = Metadata.read(stream)
                self.metadata[m.name] = dict(m.metadata)
        except Exception as e:
            self.warnings.append(
                f"{Opcode(op).name.lower()} record at offset {offset} is damaged and was "
                f"skipped ({type(e).__name__})"
            )

    def _add_channel(self, c: Channel) -> None:
        schema = self._schemas.get(c.schema_id) if c.schema_id else None
        info = ChannelInfo(
            key=c.id,
            topic=c.topic,
            msgtype=normalize_msgtype(schema.name) if schema else "",
            encoding=c.message_encoding,
            schema_encoding=schema.encoding if schema else "",
            schema=bytes(schema.data) if schema else b"",
        )
        old = self._chans.get(c.id)
        if old is None or (old.msgtype == "" and info.msgtype):
            self._chans[c.id] = info

    # --- the stream ---------------------------------------------------------------------
    def _cut(self, pos: int, why: str) -> None:
        self.partial = True
        self.warnings.append(f"log truncated or damaged at byte {pos} ({why}); read up to there")

    def _walk(self, scan: bool) -> Iterator[Msg]:
        """Apply the framing loop's events in file order (all state changes happen here)."""
        for ev in self._events(scan):
            kind, pos = ev[0], ev[1]
            self.bytes_done = pos
            if kind == _EV_CHUNK:
                buf, err, complete = ev[2], ev[3], ev[4]
                if buf is None:
                    if complete:
                        self.partial = True
                        self.warnings.append(f"chunk at offset {pos} skipped: {err}")
                elif scan:
                    self._chunk_scan(buf, pos)
                else:
                    yield from self._chunk(buf, pos, complete)
            elif kind == _EV_MESSAGE:
                yield ev[2], ev[3], ev[4]
            elif kind == _EV_META:
                self._meta_record(ev[2], ev[3], pos)
            elif kind == _EV_HEADER:
                body = ev[2]
                try:
                    n = struct.unpack_from("<I", body, 0)[0]
                    self.profile = bytes(body[4 : 4 + n]).decode("utf-8", "replace")
                except struct.error:
                    pass
            elif kind == _EV_CUT:
                self._cut(pos, ev[2])
            elif kind == _EV_TOO_BIG:
                self.partial = True
                self.warnings.append(ev[2])
            else:  # _EV_END
                return

    def _events(self, scan: bool) -> Iterator[tuple[Any, ...]]:
        """The framing loop: reads top-level records (every length checked against the bytes
        that exist) and inflates chunks; reads the file, changes nothing else."""
        f, size = self._f, self.bytes_total
        f.seek(8)
        pos = 8
        first = True
        while True:
            hdr = f.read(9)
            if len(hdr) < 9:
                yield _EV_CUT, pos, "end of file before the DataEnd record"
                return
            op, length = _HDR.unpack(hdr)
            if first and op != Opcode.HEADER:
                yield _EV_CUT, pos, f"first record has opcode {op:#x}, not Header"
                return
            first = False
            remaining = size - pos - 9
            if length > remaining:
                if op == Opcode.CHUNK:
                    body = memoryview(f.read(remaining))
                    yield _EV_CHUNK, pos, *self._inflate(body, complete=False), False
                yield _EV_CUT, pos, f"{_opname(op)} record of {length} bytes, {remaining} left"
                return
            if op in (Opcode.DATA_END, Opcode.FOOTER):
                yield _EV_END, size
                return
            if op in _SKIP or op not in _KNOWN or length > self._max:
                if length > self._max and op not in _SKIP:
                    yield (
                        _EV_TOO_BIG,
                        pos,
                        f"{_opname(op)} record at offset {pos} of {length} bytes exceeds "
                        f"max_record_bytes={self._max}; skipped",
                    )
                f.seek(length, io.SEEK_CUR)
            elif op == Opcode.MESSAGE:
                if scan:
                    f.seek(length, io.SEEK_CUR)
                else:
                    record = f.read(length)
                    if length >= _MSG.size:
                        cid, _seq, t, _pt = _MSG.unpack_from(record, 0)
                        yield _EV_MESSAGE, pos, cid, t, memoryview(record)[_MSG.size :]
            elif op == Opcode.CHUNK:
                yield _EV_CHUNK, pos, *self._inflate(self._read_reused(length), True), True
            elif op == Opcode.HEADER:
                yield _EV_HEADER, pos, f.read(length)
            else:  # schema, channel, metadata
                yield _EV_META, pos, op, memoryview(f.read(length))
            pos += 9 + length

    def _read_reused(self, n: int) -> memoryview:
        """The next ``n`` bytes in a buffer reused from record to record (fewer fresh pages);
        valid until the next call, so what outlives it is copied (``_inflate`` does)."""
        readinto = getattr(self._f, "readinto", None)
        if readinto is None:  # a minimal file object
            return memoryview(self._f.read(n))
        if len(self._rbuf) < n:
            self._rbuf = bytearray(max(n, 2 * len(self._rbuf)))
        mv = memoryview(self._rbuf)[:n]
        got = readinto(mv)
        return mv[: got or 0]

    def _inflate(self, body: memoryview, complete: bool) -> tuple[memoryview | None, str]:
        """(the chunk's records, "") or (None, why it is unusable)."""
        try:
            _t0, _t1, usize, crc, clen = _CHUNK.unpack_from(body, 0)
            p = _CHUNK.size
            if p + clen + 8 > len(body):
                raise _Corrupt("header overruns the record")
            compression = bytes(body[p : p + clen]).decode("utf-8")
            p += clen
            (rlen,) = struct.unpack_from("<Q", body, p)
            p += 8
            data = body[p : p + rlen]
            if complete and p + rlen > len(body):
                raise _Corrupt("records overrun the chunk")
            if usize > self._max:
                raise _Corrupt(f"uncompressed size {usize} exceeds max_record_bytes={self._max}")
            if compression and usize > _MAX_RATIO * max(len(data), 64):
                raise _Corrupt(f"uncompressed size {usize} implausible for {len(data)} bytes")
            out = _decompress(compression, data, usize, complete)
            if complete:
                if len(out) != usize:
                    raise _Corrupt(f"inflated to {len(out)} bytes, header says {usize}")
                if crc != 0 and (got := zlib.crc32(out)) != crc:
                    raise _Corrupt(f"CRC mismatch: expected {crc:#010x}, computed {got:#010x}")
            return out, ""
        except Exception as e:
            return None, _why(e)

    def _chunk(self, buf: memoryview, offset: int, complete: bool) -> Iterator[Msg]:
        pos, n = 0, len(buf)
        unpack_hdr, unpack_msg, msz = _HDR.unpack_from, _MSG.unpack_from, _MSG.size
        while pos + 9 <= n:
            op, length = unpack_hdr(buf, pos)
            end = pos + 9 + length
            if end > n:
                break
            if op == Opcode.MESSAGE:
                if length >= msz:
                    cid, _seq, t, _pt = unpack_msg(buf, pos + 9)
                    yield cid, t, buf[pos + 9 + msz : end]
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._meta_record(op, buf[pos + 9 : end], offset)
            pos = end
        if complete and pos != n:
            self.partial = True
            self.warnings.append(f"chunk at offset {offset}: damaged record at {pos}; rest skipped")

    def _chunk_scan(self, buf: memoryview, offset: int) -> None:
        pos, n = 0, len(buf)
        while pos + 9 <= n:
            op, length = _HDR.unpack_from(buf, pos)
            end = pos + 9 + length
            if end > n:
                break
            if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._meta_record(op, buf[pos + 9 : end], offset)
            pos = end


_KNOWN = frozenset(int(o) for o in Opcode)


def _opname(op: int) -> str:
    return Opcode(op).name.lower() if op in _KNOWN else f"opcode {op:#x}"


def _why(e: Exception) -> str:
    return str(e) if isinstance(e, _Corrupt) else f"{type(e).__name__}: {e}"
