"""Pure statistics behind the report: sensor rates and gaps, outage stretches, ATE.

Times are int64 nanoseconds; rates Hz; gaps and durations seconds; positions metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["SensorStats", "sensor_stats", "false_stretches", "Ate", "ate_translation"]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SensorStats:
    """Rate and gaps of one sensor stream: a gap is a step over ``gap_factor`` median steps."""

    name: str
    n: int
    rate_hz: float
    max_gap_s: float
    gaps: list[tuple[int, int]] = field(default_factory=list)

    @property
    def n_gaps(self) -> int:
        return len(self.gaps)


def sensor_stats(name: str, t_ns: I64, *, gap_factor: float = 3.0) -> SensorStats:
    """Median rate (1 / median step) and the gaps of a stream of timestamps (sorted here)."""
    t = np.sort(np.asarray(t_ns, dtype=np.int64))
    if t.size < 2:
        return SensorStats(name, int(t.size), 0.0, 0.0)
    dt = np.diff(t)
    pos = dt[dt > 0]
    med = float(np.median(pos)) if pos.size else 0.0
    rate = 1e9 / med if med > 0 else 0.0
    idx = np.flatnonzero(dt > gap_factor * med) if med > 0 else np.array([], dtype=np.int64)
    gaps = [(int(t[i]), int(t[i + 1])) for i in idx]
    return SensorStats(name, int(t.size), rate, float(dt.max()) / 1e9, gaps)


def false_stretches(t_ns: I64, ok: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Maximal runs of ``ok == False`` as (first t_ns, last t_ns) pairs, in time order."""
    t = np.asarray(t_ns, dtype=np.int64)
    bad = ~np.asarray(ok, dtype=bool)
    if t.size == 0 or not bad.any():
        return []
    d = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(int(t[s]), int(t[e])) for s, e in zip(starts, ends, strict=True)]


@dataclass(frozen=True)
class Ate:
    """Absolute trajectory error after the least-squares translation alignment (metres)."""

    rmse_m: float
    max_m: float
    n: int
    offset_m: tuple[float, float, float]
    errors_m: F64


def ate_translation(t_est: I64, xyz_est: F64, t_gt: I64, xyz_gt: F64) -> Ate | None:
    """ATE of an estimate against ground truth interpolated at the estimate's times.

    Both are in world frames with absolute heading (magnetometer) and z = -depth, differing
    by a horizontal origin, so only a translation is fitted (the mean difference), no
    rotation or scale. Estimate times outside the ground truth's span are left out.
    """
    te, tg = np.asarray(t_est, np.int64), np.asarray(t_gt, np.int64)
    pe, pg = np.asarray(xyz_est, np.float64), np.asarray(xyz_gt, np.float64)
    if te.size == 0 or tg.size < 2:
        return None
    order = np.argsort(tg)
    tg, pg = tg[order], pg[order]
    inside = (te >= tg[0]) & (te <= tg[-1])
    if not inside.any():
        return None
    te, pe = te[inside], pe[inside]
    x = (te - tg[0]).astype(np.float64)
    xg = (tg - tg[0]).astype(np.float64)
    gi = np.stack([np.interp(x, xg, pg[:, k]) for k in range(3)], axis=1)
    offset = (gi - pe).mean(axis=0)
    err = np.linalg.norm(pe + offset - gi, axis=1)
    return Ate(
        float(np.sqrt(np.mean(err**2))),
        float(err.max()),
        int(err.size),
        (float(offset[0]), float(offset[1]), float(offset[2])),
        err,
    )
