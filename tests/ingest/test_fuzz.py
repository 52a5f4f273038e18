"""Untrusted input: random bytes and mutated valid logs through the whole ingest path.

The only failure allowed is the project's own IngestError (never InternalIngestError, another
exception, a hang or unbounded memory)."""

from __future__ import annotations

import atexit
import os
import resource
import shutil
import struct
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from logs import SampleLog, records, sample_messages, write_mcap

from pipelines.ingest import IngestError, InternalIngestError, ingest_log
from pipelines.ingest.mcap_source import MCAP_MAGIC

_TMP = Path(tempfile.mkdtemp(prefix="nav2goal-fuzz-"))
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)


def _seed_logs() -> dict[str, bytes]:
    log = sample_messages(n_imu=8)
    small = SampleLog([m for m in log.messages if m.topic != "/down/image/compressed"])
    out = {}
    for name, kw in {
        "zstd": {"chunk_size": 1024},
        "lz4": {"compression": "lz4", "chunk_size": 1024},
        "unchunked": {"chunked": False},
    }.items():
        out[name] = write_mcap(_TMP / f"seed-{name}.mcap", small, **kw).read_bytes()  # type: ignore[arg-type]
    return out


SEEDS = _seed_logs()


def _run(data: bytes) -> None:
    p = _TMP / "case.mcap"
    p.write_bytes(data)
    lake = Path(tempfile.mkdtemp(dir=_TMP))
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        r = ingest_log(p, lake)
        assert r.status in ("ok", "partial")
    except InternalIngestError:
        raise
    except IngestError:
        pass
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    assert grown_mb < 200, f"peak RSS grew {grown_mb:.0f} MB"


# NAV2GOAL_FUZZ_EXAMPLES=2000 for a long run; the default keeps the suite fast
_settings = settings(
    max_examples=int(os.environ.get("NAV2GOAL_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=os.environ.get("NAV2GOAL_FUZZ_RANDOM") is None,
)


@_settings
@given(st.binary(max_size=2048), st.booleans())
def test_random_bytes(data: bytes, with_magic: bool) -> None:
    _run((MCAP_MAGIC if with_magic else b"") + data)


@_settings
@given(
    st.sampled_from(sorted(SEEDS)),
    st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(1, 255)), min_size=1, max_size=8),
)
def test_flipped_bytes(seed: str, flips: list[tuple[int, int]]) -> None:
    data = bytearray(SEEDS[seed])
    for pos, x in flips:
        data[8 + pos % (len(data) - 8)] ^= x
    _run(bytes(data))


@_settings
@given(st.sampled_from(sorted(SEEDS)), st.integers(0, 1 << 20), st.integers(0, 64))
def test_cut_records(seed: str, at: int, drop: int) -> None:
    data = SEEDS[seed]
    recs = list(records(data))
    _op, start, end = recs[at % len(recs)]
    # cut the record short, dropping some of its bytes but keeping what follows
    k = min(drop, end - start - 1)
    _run(data[: end - k] + data[end:])


@_settings
@given(
    st.sampled_from(sorted(SEEDS)),
    st.integers(0, 1 << 20),
    st.sampled_from([2**31 - 1, 2**32 - 1, 2**40, 2**63, 2**64 - 1]),
    st.integers(0, 40),
)
def test_absurd_lengths(seed: str, at: int, length: int, inner: int) -> None:
    data = bytearray(SEEDS[seed])
    recs = list(records(bytes(data)))
    _op, start, end = recs[at % len(recs)]
    # either the record's own length or a length field inside it (strings, chunk sizes)
    pos = start + 1 if inner == 0 else min(start + 9 + inner, end - 8)
    struct.pack_into("<Q", data, pos, length) if inner % 2 == 0 else struct.pack_into(
        "<I", data, pos, length & 0xFFFFFFFF
    )
    _run(bytes(data))


@pytest.mark.parametrize("seed", sorted(SEEDS))
def test_seeds_ingest_ok(seed: str) -> None:
    p = _TMP / f"seed-{seed}.mcap"
    r = ingest_log(p, _TMP / "seedlake")
    assert r.status == "ok" and r.rows["imu"] == 8
