"""The closed-loop stage's lake reads: trajectories for spliced missions leave out the logged
stretches that ended in a collision."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipelines.closedloop.lake_io import collision_times_ns, log_collisions, read_trajectories
from storage import Lake

T0 = 1_700_000_000_000_000_000


def _log(root: Path, log_id: str, collisions_s: list[float], kind: str = "terrain") -> None:
    """A straight 60 s log at 6 Hz, 0.4 m/s east, one segment, with logged collisions."""
    t = [T0 + int(round(k / 6 * 1e9)) for k in range(360)]
    x = [0.4 * k / 6 for k in range(360)]
    run = {"collisions_json": json.dumps([[T0 + int(c * 1e9), kind, 0, 0, 0]
                                          for c in collisions_s])}  # fmt: skip
    with Lake(root).transaction() as tx:
        tx.write("logs", log_id, {
            "log_id": [log_id], "source_uri": ["test"], "sha256": ["0"], "bytes": [0],
            "start_ns": [t[0]], "end_ns": [t[-1]], "n_messages": [len(t)], "topics": [[]],
            "status": ["ok"], "warnings": [[]], "pipeline_version": ["test"],
            "ingested_at": [None], "metadata_json": [json.dumps({"nav2goal.run": run})],
        })  # fmt: skip
        tx.write("samples", log_id, {
            "log_id": [log_id] * len(t), "t_ns": t, "frame_idx": list(range(len(t))),
            "yaw_class": [0] * len(t), "pitch_class": [0] * len(t), "x": x,
            "y": [0.0] * len(t), "z": [-2.0] * len(t), "yaw": [0.0] * len(t),
            "segment_id": [0] * len(t),
        })  # fmt: skip


def test_trajectories_are_cut_around_logged_collisions(tmp_path: Path) -> None:
    _log(tmp_path, "aaaa000000000001", [20.0, 50.0])
    _log(tmp_path, "aaaa000000000002", [])
    lake = Lake(tmp_path)
    assert list(collision_times_ns(lake, "aaaa000000000001") - T0) == [20 * 10**9, 50 * 10**9]
    assert log_collisions(tmp_path) == {"aaaa000000000001": 2, "aaaa000000000002": 0}
    assert log_collisions(tmp_path, ("edge",)) == {"aaaa000000000001": 0, "aaaa000000000002": 0}
    whole = read_trajectories(tmp_path)
    assert sorted(len(t.xy) for t in whole) == [360, 360]
    cut = read_trajectories(tmp_path, collision_cut_s=(6.0, 2.0))
    pieces = sorted((t for t in cut if t.name.startswith("aaaa000000000001")),
                    key=lambda t: t.xy[0, 0])  # fmt: skip
    assert len(pieces) == 3 and len([t for t in cut if "0002" in t.name]) == 1
    # kept: before 14 s, 22-44 s, after 52 s (x = 0.4 m/s * t)
    ends = [(round(p.xy[0, 0] / 0.4, 2), round(p.xy[-1, 0] / 0.4, 2)) for p in pieces]
    assert ends[0][1] < 14.0 and ends[1][0] > 22.0 and ends[1][1] < 44.0 and ends[2][0] > 52.0
    flown = np.concatenate([p.xy[:, 0] / 0.4 for p in pieces])
    assert not np.any((flown >= 14.0) & (flown <= 22.0)) and not np.any(
        (flown >= 44) & (flown <= 52)
    )


def test_collisions_by_kind(tmp_path: Path) -> None:
    _log(tmp_path, "aaaa000000000003", [10.0, 11.0, 12.0], kind="edge")
    lake = Lake(tmp_path)
    assert len(collision_times_ns(lake, "aaaa000000000003")) == 3
    assert len(collision_times_ns(lake, "aaaa000000000003", ("terrain",))) == 0
    assert log_collisions(tmp_path, ("edge",)) == {"aaaa000000000003": 3}
