"""Hindsight goal relabelling: the pure, vectorised core (numpy arrays in, arrays out).

The paper's rule with its bounds made explicit: the steps of a segment are t = 0, ..., T-1;
for step t a goal step offset ``dt`` is drawn uniformly from the integers
{1, ..., min(tau, T-1-t)} (so t+dt is a step of the same segment and the last step has no goal),
and the goal is the displacement from pose t to pose t+dt in the planar body frame at t
(x forward, y left, metres), with range (metres) and bearing (radians in (-pi, pi],
anticlockwise from forward).

Both the materialised ``goals`` table and the training loader's per-epoch sampler call
:func:`sample_goals`; :func:`goal_seed` derives the per-log seed so that adding a log never
changes another log's goals.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields

import numpy as np

from pipelines.relabel.errors import InputError

__all__ = ["GoalBatch", "sample_goals", "body_frame_goal", "polar", "goal_seed"]

_F64 = np.float64


@dataclass(frozen=True, eq=False)
class GoalBatch:
    """Goals as equal-length arrays, one element per goal, ordered by (src, k).

    - ``src``: int64 row index (into the input arrays) of the sample the goal belongs to.
    - ``dst``: int64 row index of the goal pose (always a valid row, never -1).
    - ``dt_steps``: int32 step offset dst - src for positives; -1 for negatives.
    - ``gx, gy``: float64 metres, planar body frame at ``src`` (x forward, y left).
    - ``g_range``: float64 metres; ``g_bearing``: float64 radians in (-pi, pi],
      anticlockwise from forward.
    - ``negative``: bool, the goal is a pose of another segment (ViNT-style negative).
    - ``k``: int32 index of the goal among the ``k`` drawn for its sample.
    """

    src: np.ndarray
    dst: np.ndarray
    dt_steps: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    g_range: np.ndarray
    g_bearing: np.ndarray
    negative: np.ndarray
    k: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.src)
        bad = [f.name for f in fields(self) if len(getattr(self, f.name)) != n]
        if bad:
            raise InputError(f"GoalBatch: arrays {bad} differ in length from src ({n})")

    def __len__(self) -> int:
        return len(self.src)

    @classmethod
    def empty(cls) -> GoalBatch:
        i64, f64 = np.empty(0, np.int64), np.empty(0, _F64)
        return cls(
            i64, i64.copy(), np.empty(0, np.int32), f64, f64.copy(), f64.copy(), f64.copy(),
            np.empty(0, bool), np.empty(0, np.int32),
        )  # fmt: skip

    @classmethod
    def concat(cls, batches: list[GoalBatch], offsets: list[int]) -> GoalBatch:
        """Join batches drawn over separate row ranges, shifting src/dst by each offset."""
        if not batches:
            return cls.empty()
        cat = {f.name: np.concatenate([getattr(b, f.name) for b in batches]) for f in fields(cls)}
        shift = np.repeat(np.asarray(offsets, np.int64), [len(b) for b in batches])
        cat["src"] = cat["src"] + shift
        cat["dst"] = cat["dst"] + shift
        return cls(**cat)


def body_frame_goal(
    x0: np.ndarray, y0: np.ndarray, yaw0: np.ndarray, x1: np.ndarray, y1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Planar displacement from (x0, y0) to (x1, y1) (world, metres) in the body frame at yaw0.

    ``yaw0`` is the heading in radians, anticlockwise from world +x (east). Returns
    ``(gx, gy)``: metres forward and to the left of the body at pose 0.
    """
    dx = np.asarray(x1, _F64) - np.asarray(x0, _F64)
    dy = np.asarray(y1, _F64) - np.asarray(y0, _F64)
    c, s = np.cos(yaw0), np.sin(yaw0)
    return c * dx + s * dy, c * dy - s * dx


def polar(gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range (metres) and bearing (radians in (-pi, pi], anticlockwise from forward)."""
    gx, gy = np.asarray(gx, _F64), np.asarray(gy, _F64)
    bearing = np.arctan2(gy, gx)
    bearing = np.where(bearing <= -np.pi, np.pi, bearing)  # -pi is outside (-pi, pi]
    return np.hypot(gx, gy), bearing


def goal_seed(seed: int, log_id: str, epoch: int = 0) -> int:
    """The seed of one log's goals: a 63-bit hash of (seed, log_id, epoch).

    The materialised ``goals`` table uses epoch 0; the training sampler uses the epoch number.
    """
    h = hashlib.sha256(f"nav2goal.relabel:{int(seed)}:{log_id}:{int(epoch)}".encode()).digest()
    return int.from_bytes(h[:8], "little") >> 1


def _uniform_below(rng: np.random.Generator, high: np.ndarray) -> np.ndarray:
    """Unbiased integers in [0, high) elementwise (high >= 1), int64."""
    if high.size == 0:
        return np.empty(0, np.int64)
    return rng.integers(0, high, dtype=np.int64)


def _check(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, seg: np.ndarray, elig: np.ndarray | None
) -> None:
    n = len(seg)
    for name, a in (("x", x), ("y", y), ("yaw", yaw)) + (
        (("eligible", elig),) if elig is not None else ()
    ):
        if a.ndim != 1 or len(a) != n:
            raise InputError(f"sample_goals: {name} has shape {a.shape}, expected ({n},)")


def sample_goals(
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    segment_id: np.ndarray,
    *,
    tau: int,
    k: int = 1,
    seed: int,
    eligible: np.ndarray | None = None,
    negative_fraction: float = 0.0,
) -> GoalBatch:
    """Draw ``k`` hindsight goals for every sample that can have one.

    Inputs are per-sample arrays of one log: ``x, y`` world metres, ``yaw`` radians
    (anticlockwise from east), ``segment_id`` any integer key. Rows must be in step order
    within each segment and each segment's rows contiguous (sorted by (segment_id, step)).
    Several logs can be passed at once with a global segment key (e.g. log index * 2**32 +
    segment_id); they then share one random stream.

    ``eligible`` (bool, default all true) marks rows with good localisation: an ineligible row
    neither gets nor serves as a goal, and it splits its segment into runs of contiguous
    eligible rows, within which t and T are counted. A sample at step t of a run of length T
    gets goals iff T-1-t >= 1; each goal has dt uniform on {1, ..., min(tau, T-1-t)}.

    With ``negative_fraction`` f > 0, each goal is, with probability f, replaced by a
    negative: ``dst`` a uniformly drawn eligible row of another segment (``dt_steps`` = -1,
    ``negative`` true). Where no other segment has an eligible row, no negative is made.

    Deterministic: the same inputs and ``seed`` give identical arrays (numpy PCG64). The dt
    draws do not depend on ``negative_fraction``.
    """
    x = np.asarray(x, _F64)
    y = np.asarray(y, _F64)
    yaw = np.asarray(yaw, _F64)
    seg = np.asarray(segment_id)
    elig = None if eligible is None else np.asarray(eligible, bool)
    _check(x, y, yaw, seg, elig)
    if tau < 1:
        raise InputError(f"sample_goals: tau must be >= 1, got {tau}")
    if k < 1:
        raise InputError(f"sample_goals: k must be >= 1, got {k}")
    if not 0.0 <= negative_fraction < 1.0:
        raise InputError(
            f"sample_goals: negative_fraction must be in [0, 1), got {negative_fraction}"
        )
    n = len(seg)
    if n == 0:
        return GoalBatch.empty()

    # Segment blocks (contiguity check) and runs of eligible rows within them.
    seg_change = np.empty(n, bool)
    seg_change[0] = True
    np.not_equal(seg[1:], seg[:-1], out=seg_change[1:])
    seg_start = np.flatnonzero(seg_change)
    if len(np.unique(seg[seg_start])) != len(seg_start):
        raise InputError(
            "sample_goals: segment_id rows are not contiguous (sort by (segment_id, step))"
        )
    if elig is None:
        run_change, ok_row = seg_change, None
    else:
        run_change = seg_change.copy()
        run_change[1:] |= elig[1:] != elig[:-1]
        ok_row = elig
    run_start = np.flatnonzero(run_change)
    run_len = np.diff(np.append(run_start, n))
    run_of = np.cumsum(run_change) - 1
    t = np.arange(n, dtype=np.int64) - run_start[run_of]
    max_dt = np.minimum(np.int64(tau), run_len[run_of] - 1 - t)
    has_goal = max_dt >= 1 if ok_row is None else (max_dt >= 1) & ok_row
    srcs = np.flatnonzero(has_goal).astype(np.int64)
    ns = len(srcs)
    if ns == 0:
        return GoalBatch.empty()

    rng = np.random.Generator(np.random.PCG64(seed))
    src = np.repeat(srcs, k)
    dt = (_uniform_below(rng, np.repeat(max_dt[srcs], k)) + 1).astype(np.int32)
    dst = src + dt
    negative = np.zeros(ns * k, bool)
    if negative_fraction > 0.0:
        negative, dst, dt = _negatives(rng, src, dst, dt, seg_change, elig, negative_fraction)

    # Trig once per source row, then broadcast to its k goals.
    c = np.repeat(np.cos(yaw[srcs]), k)
    s = np.repeat(np.sin(yaw[srcs]), k)
    dx = x[dst] - x[src]
    dy = y[dst] - y[src]
    gx = c * dx + s * dy
    gy = c * dy - s * dx
    g_range, g_bearing = polar(gx, gy)
    kk = np.tile(np.arange(k, dtype=np.int32), ns)
    return GoalBatch(src, dst, dt, gx, gy, g_range, g_bearing, negative, kk)


def _negatives(
    rng: np.random.Generator,
    src: np.ndarray,
    dst: np.ndarray,
    dt: np.ndarray,
    seg_change: np.ndarray,
    elig: np.ndarray | None,
    fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replace a ``fraction`` of goals by an eligible row of another segment."""
    n = len(seg_change)
    m = len(src)
    flip = rng.random(m) < fraction
    pool = np.arange(n, dtype=np.int64) if elig is None else np.flatnonzero(elig).astype(np.int64)
    block_of = np.cumsum(seg_change) - 1  # segment block of every row
    n_blocks = int(block_of[-1]) + 1
    per_block = np.bincount(block_of[pool], minlength=n_blocks)
    first = np.concatenate([[0], np.cumsum(per_block)[:-1]])  # offset of block in pool
    b = block_of[src]
    cand = len(pool) - per_block[b]
    flip &= cand > 0
    r = rng.integers(0, np.maximum(cand, 1), dtype=np.int64)  # index among other segments' rows
    r = np.where(r >= first[b], r + per_block[b], r)
    neg_dst = pool[np.minimum(r, len(pool) - 1)]
    return flip, np.where(flip, neg_dst, dst), np.where(flip, np.int32(-1), dt).astype(np.int32)
