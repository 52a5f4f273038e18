"""Damaged and bad input: truncation at every offset, corrupt chunks, clear errors, no-ops."""

from __future__ import annotations

import io
import os
import shutil
import struct
from pathlib import Path

import pytest
from logs import SampleLog, records, sample_messages, write_mcap

from pipelines.ingest import (
    IngestError,
    MissingTopicError,
    NotALogError,
    TopicMap,
    TopicTypeError,
    UnsupportedEncodingError,
    ingest_log,
)
from pipelines.ingest.detect import open_log
from pipelines.ingest.mcap_source import MCAP_MAGIC, McapSource
from storage import Lake

MSG, CHUNK = 0x05, 0x06


def _small() -> SampleLog:
    """A tiny log (10 messages, 3 topics, a custom type) for cutting at every offset."""
    log = sample_messages(n_imu=6)
    keep = ("/imu/data", "/pressure", "/cmd/action")
    return SampleLog([m for m in log.messages if m.topic in keep])


def _count(path: Path | bytes) -> tuple[int, bool]:
    src = McapSource(io.BytesIO(path)) if isinstance(path, bytes) else open_log(path)
    try:
        n = sum(1 for _ in src.messages())
        return n, src.partial
    finally:
        src.close()


def _lake_files(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize("layout", ["unchunked", "chunked-uncompressed"])
def test_every_truncation_offset_reads_every_complete_message(layout: str, tmp_path: Path) -> None:
    """The message stream of ingest (what ``logs.n_messages`` counts) at every cut offset."""
    kw: dict[str, object] = {"index": False, "summary_extras": False}
    kw |= {"chunked": False} if layout == "unchunked" else {"compression": "none", "chunk_size": 1}
    full = write_mcap(tmp_path / "full.mcap", _small(), **kw).read_bytes()  # type: ignore[arg-type]
    # a message is complete once its record is: unchunked, the Message record; chunked with
    # one message per chunk, the Message record is the chunk's last, ending with the chunk
    ends = [end for op, _s, end in records(full) if op in (MSG, CHUNK)]
    assert len(ends) == len(_small().messages)
    for off in range(len(MCAP_MAGIC), len(full)):
        n, partial = _count(full[:off])
        assert n == sum(1 for e in ends if e <= off), off
        assert partial, off
    assert _count(full) == (len(ends), False)


def test_truncated_logs_ingest_as_partial(tmp_path: Path) -> None:
    log = _small()
    full = write_mcap(tmp_path / "full.mcap", log, chunked=False).read_bytes()
    ends = [end for op, _s, end in records(full) if op == MSG]
    cut = tmp_path / "cut.mcap"
    offsets = sorted({8, 9, 30, ends[0] - 1, ends[0], ends[5] + 3, ends[-1], len(full) - 1})
    for off in offsets:
        cut.write_bytes(full[:off])
        r = ingest_log(cut, tmp_path / "lake")
        assert r.status == "partial", off
        assert r.n_messages == sum(1 for e in ends if e <= off), off
        assert any("truncated" in w for w in r.warnings)
        row = Lake(tmp_path / "lake").read("logs", r.log_id).row(0, named=True)
        assert row["status"] == "partial" and row["n_messages"] == r.n_messages


_SLICES = 4


@pytest.mark.slow
@pytest.mark.parametrize("part", range(_SLICES))
def test_every_truncation_offset_ingests_exactly_what_is_complete(
    part: int, tmp_path: Path
) -> None:
    """The whole ingest path (stream, converters, lake) at every cut offset of a tiny log:
    never an exception other than the clear IngestError of a file too short to be a log, and
    ``logs.n_messages`` is exactly the complete messages before the cut. Split in slices so
    that pytest-xdist spreads the ~6 k ingests over the workers."""
    full = write_mcap(tmp_path / "full.mcap", _small(), chunked=False).read_bytes()
    ends = [end for op, _s, end in records(full) if op == MSG]
    cut = tmp_path / "cut.mcap"
    for off in range(part, len(full), _SLICES):
        cut.write_bytes(full[:off])
        lake = tmp_path / f"lake{off}"  # one lake per cut: each cut is a different log
        if off < len(MCAP_MAGIC):
            with pytest.raises(NotALogError):
                ingest_log(cut, lake)
            continue
        r = ingest_log(cut, lake)
        assert (r.status, r.n_messages) == ("partial", sum(1 for e in ends if e <= off)), off
        assert Lake(lake).read("logs")["n_messages"].to_list() == [r.n_messages], off
        shutil.rmtree(lake)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_cut_compressed_log_keeps_complete_chunks(compression: str, tmp_path: Path) -> None:
    log = sample_messages()
    full = write_mcap(tmp_path / "f.mcap", log, compression=compression, chunk_size=2048)
    data = full.read_bytes()
    chunks = [(s, e) for op, s, e in records(data) if op == CHUNK]
    assert len(chunks) >= 3
    # cut right after the second chunk: at least the messages of the first two chunks
    cut = tmp_path / "c.mcap"
    cut.write_bytes(data[: chunks[1][1]])
    first_two = _count_chunks(data, chunks[:2])
    r = ingest_log(cut, tmp_path / "lake")
    assert r.status == "partial" and r.n_messages >= first_two
    assert r.n_messages < len(log.messages)


def _count_chunks(data: bytes, chunks: list[tuple[int, int]]) -> int:
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    n = 0
    for s, e in chunks:
        c = Chunk.read(ReadDataStream(io.BytesIO(data[s + 9 : e])))
        n += sum(1 for r in breakup_chunk(c) if type(r).__name__ == "Message")
    return n


def test_flipped_byte_in_a_chunk_skips_that_chunk(tmp_path: Path) -> None:
    log = sample_messages()
    data = bytearray(write_mcap(tmp_path / "f.mcap", log, chunk_size=2048).read_bytes())
    chunks = [(s, e) for op, s, e in records(bytes(data)) if op == CHUNK]
    s, e = chunks[1]
    lost = _count_chunks(bytes(data), [chunks[1]])
    data[e - 10] ^= 0xFF  # inside the compressed records of the second chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = ingest_log(bad, tmp_path / "lake")
    assert r.status == "partial"
    assert any(f"chunk at offset {s}" in w for w in r.warnings), r.warnings
    assert r.n_messages == len(log.messages) - lost


def test_reingest_is_a_noop(sample_mcap: Path, tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    a = ingest_log(sample_mcap, lake)
    before = _lake_files(lake)
    b = ingest_log(sample_mcap, lake)
    assert b.skipped and b.log_id == a.log_id and b.rows == a.rows
    assert _lake_files(lake) == before
    assert Lake(lake).read("imu").height == a.rows["imu"]
    c = ingest_log(sample_mcap, lake, config=a_force())
    assert not c.skipped and Lake(lake).read("imu").height == a.rows["imu"]  # replaced, no dup


def a_force():  # noqa: ANN201
    from pipelines.ingest import IngestConfig

    return IngestConfig(force=True)


def test_not_a_log(tmp_path: Path) -> None:
    (tmp_path / "t.txt").write_text("hello world\n")
    (tmp_path / "e.mcap").write_bytes(b"")
    (tmp_path / "empty_dir").mkdir()
    for p in ("t.txt", "e.mcap", "empty_dir", "missing.mcap"):
        with pytest.raises(NotALogError, match=p):
            ingest_log(tmp_path / p, tmp_path / "lake")
    assert not (tmp_path / "lake").exists() or not any((tmp_path / "lake").rglob("*.parquet"))


def test_mapped_topic_missing_leaves_lake_as_it_was(sample_mcap: Path, tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    ingest_log(sample_mcap, lake)
    before = _lake_files(lake)
    tm = TopicMap.model_validate({"topics": {"/nope": {"table": "imu"}}})
    other = tmp_path / "other.mcap"
    write_mcap(other, sample_messages(n_imu=9))
    with pytest.raises(MissingTopicError, match="/nope"):
        ingest_log(other, lake, topic_map=tm)
    tm2 = TopicMap.model_validate({"topics": {"/mag": {"table": "imu"}}})
    with pytest.raises(TopicTypeError, match="/mag"):
        ingest_log(other, lake, topic_map=tm2)
    assert _lake_files(lake) == before


def test_topic_map_file(sample_mcap: Path, tmp_path: Path) -> None:
    toml = tmp_path / "map.toml"
    toml.write_text(
        "[depth]\nwater_density_kg_m3 = 1000.0\n\n"
        '[topics."/onboard/odom"]\ntable = "ground_truth"\n\n'
        '[topics."/ground_truth/pose"]\ntable = "skip"\n\n'
        '[topics."/front/image/compressed"]\ntable = "frames"\ncamera = "bow"\n'
    )
    r = ingest_log(sample_mcap, tmp_path / "lake", topic_map=toml)
    lake = Lake(tmp_path / "lake")
    assert "onboard_odom" not in r.rows and r.rows["ground_truth"] == 5
    assert set(lake.read("frames", r.log_id)["camera"]) == {"bow", "down"}
    d = lake.read("depth", r.log_id)
    assert abs(d["depth_m"][1] - 1025 / 1000) < 1e-9
    bad = tmp_path / "bad.toml"
    bad.write_text('[topics."/x"]\ntable = "nonsense"\n')
    with pytest.raises(IngestError, match="topics.*/x.*table"):
        ingest_log(sample_mcap, tmp_path / "lake", topic_map=bad)


def test_unsupported_encoding_of_a_mapped_topic(tmp_path: Path) -> None:
    # rewrite the /imu/data channel's message encoding to 'protobuf'
    p = write_mcap(tmp_path / "x.mcap", _small(), chunked=False)
    data = p.read_bytes().replace(b"\x03\x00\x00\x00cdr", b"\x03\x00\x00\x00xyz")
    p.write_bytes(data)
    tm = TopicMap.model_validate({"topics": {"/imu/data": {"table": "imu"}}})
    with pytest.raises(UnsupportedEncodingError, match="/imu/data.*xyz"):
        ingest_log(p, tmp_path / "lake", topic_map=tm)
    r = ingest_log(p, tmp_path / "lake")  # without a map: skipped with a warning
    assert r.rows == {} and any("xyz" in w for w in r.warnings)


def test_absurd_lengths_are_not_allocated(tmp_path: Path) -> None:
    data = bytearray(write_mcap(tmp_path / "f.mcap", _small(), chunked=False).read_bytes())
    recs = list(records(bytes(data)))
    op, s, _e = recs[3]
    struct.pack_into("<Q", data, s + 1, 2**62)
    p = tmp_path / "absurd.mcap"
    p.write_bytes(bytes(data))
    r = ingest_log(p, tmp_path / "lake")
    assert r.status == "partial" and any(f"byte {s}" in w for w in r.warnings)
    assert os.path.getsize(p) < 1 << 20
