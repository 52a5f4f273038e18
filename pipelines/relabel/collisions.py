"""Logged collisions of a simulated log and the samples around them.

The simulator writes each run's collisions into its ``nav2goal.run`` MCAP metadata record
(``collisions_json``: rows ``[t_ns, kind, x, y, z]``, kind ``terrain`` for the reef or
``edge`` for the simulated world's boundary); ingest keeps every metadata record in the
``logs`` table's ``metadata_json``. Logs of real robots carry none: nothing is cut.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from storage import Lake

__all__ = ["collision_times_ns", "cut_mask", "log_metadata"]


def log_metadata(lake: Lake, log_id: str) -> dict[str, Any]:
    """A log's MCAP metadata records (``{record: {key: value}}``) as ingest stored them."""
    if not lake.has("logs", log_id):
        return {}
    df = lake.scan("logs", log_id).select("metadata_json").collect()
    if df.height == 0 or df["metadata_json"][0] is None:
        return {}
    out: dict[str, Any] = json.loads(df["metadata_json"][0])
    return out


def collision_times_ns(
    lake: Lake, log_id: str, kinds: tuple[str, ...] | None = None
) -> NDArray[np.int64]:
    """Times (ns) of a simulated log's logged collisions of the given ``kinds`` ('terrain',
    'edge'; None: all); empty for logs without the record."""
    rec = log_metadata(lake, log_id).get("nav2goal.run", {})
    rows = json.loads(rec.get("collisions_json", "[]"))
    return np.array(
        [int(r[0]) for r in rows if kinds is None or (len(r) > 1 and r[1] in kinds)],
        dtype=np.int64,
    )


def cut_mask(
    t_ns: NDArray[np.int64], collisions_ns: NDArray[np.int64], before_ns: int, after_ns: int
) -> NDArray[np.bool_]:
    """True where ``t_ns`` lies from ``before_ns`` ahead of a collision to ``after_ns`` past it."""
    t = np.asarray(t_ns, dtype=np.int64)
    out = np.zeros(len(t), bool)
    if before_ns or after_ns:
        for tc in np.asarray(collisions_ns, dtype=np.int64):
            out |= (t >= tc - before_ns) & (t <= tc + after_ns)
    return out
