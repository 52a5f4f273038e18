"""A periodic surge (wave orbital velocity) in the water-speed residual, found where VO tracks.

Swell moves the water to and fro at its period (seconds); a robot swimming at a constant
thrust is carried with it. Under the speed prior ``v - c = R (u, 0, 0)`` (graph.py) that
motion is a residual of tenths of a metre per second, and over a VO outage of a few periods
the prior's pull is towards the residual's mean over a partial cycle: a velocity error of about
``a P / (pi T)`` over an outage of T seconds (a surge of amplitude a, period P), which the
graph integrates into metres. Modelled as ``s(t) = A cos(w t) + D sin(w t)`` with a slowly
wandering phasor (A, D), the residual falls to the VO's noise and the prior bridges outages
with it. Marine navigation filters model the wave-frequency motion the same way, at the
dominant wave frequency estimated from the data.

:func:`fit_surge` finds the period as the sinusoid that explains most of the fast part of the
horizontal water-speed residual over VO-tracked keyframes (a least-squares periodogram: gaps
allowed); frames: world ENU, times in seconds from the log start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["SurgeFit", "water_speed_residual", "fit_surge", "surge_basis"]

F64 = NDArray[np.float64]
BoolA = NDArray[np.bool_]


@dataclass(frozen=True)
class SurgeFit:
    """The best sinusoid of the fast water-speed residual.

    ``period_s`` its period; ``a``, ``d`` (2,) m/s the world x/y amplitudes of its cosine and
    sine parts (``s(t) = a cos(w t) + d sin(w t)``, w = 2 pi / period, t from the log start);
    ``explained`` the fraction of the residual's variance it explains; ``rms_before`` and
    ``rms_after`` (m/s) the detrended residual's RMS without and with it; ``n`` the VO pairs
    used (outliers left out).
    """

    period_s: float
    a: F64
    d: F64
    explained: float
    rms_before: float
    rms_after: float
    n: int

    @property
    def amplitude_mps(self) -> float:
        """Largest speed of the fitted surge (m/s)."""
        w = np.linspace(0.0, np.pi, 181)
        s = np.cos(w)[:, None] * self.a + np.sin(w)[:, None] * self.d
        return float(np.max(np.linalg.norm(s, axis=1)))


def water_speed_residual(
    t: F64, vo_ok: BoolA, vo_t: F64, init_r: F64, thrust_mps: float, min_pairs: int = 61
) -> tuple[F64, F64] | None:
    """Times (s, mid-pair) and the horizontal water-speed residual ``v - R (u, 0, 0)`` (m/s,
    world x/y) over VO-tracked pairs: ``v`` the metric VO velocity (``vo_t`` in the body frame
    of the pair's first keyframe, rotated by ``init_r``), ``u`` the thrust speed along the
    nose. None with fewer than ``min_pairs`` tracked pairs."""
    k = np.flatnonzero(vo_ok[1:]) + 1
    if len(k) < min_pairs:
        return None
    dt = t[k] - t[k - 1]
    v = np.einsum("nij,nj->ni", init_r[k - 1], vo_t[k]) / dt[:, None]
    nose = 0.5 * (init_r[k - 1][:, :, 0] + init_r[k][:, :, 0])
    res = v[:, :2] - thrust_mps * nose[:, :2]
    return 0.5 * (t[k] + t[k - 1]), np.asarray(res, dtype=np.float64)


def surge_basis(t: F64, period_s: float) -> F64:
    """(n, 2): cos and sin of ``2 pi t / period_s``."""
    w = 2.0 * np.pi / period_s
    return np.column_stack([np.cos(w * t), np.sin(w * t)])


def _trend_basis(t: F64, trend_s: float) -> F64:
    """Legendre polynomials of time up to one degree per ``trend_s`` of record (the current's
    slow change; a running median would not do: a sinusoid's values crowd at its extremes, and
    the median of a window of them jumps between the two)."""
    span = max(float(t[-1] - t[0]), 1e-9)
    deg = max(int(np.ceil(span / trend_s)), 1)
    x = 2.0 * (t - t[0]) / span - 1.0
    return np.asarray(np.polynomial.legendre.legvander(x, deg), dtype=np.float64)


def _lsq(x: F64, y: F64, keep: BoolA) -> tuple[F64, F64]:
    c = np.asarray(np.linalg.lstsq(x[keep], y[keep], rcond=None)[0], dtype=np.float64)
    return c, y - x @ c


def _explained(t: F64, res: F64, trend: F64, keep: BoolA, periods: F64) -> tuple[F64, F64]:
    """Per period: the fraction of the detrended residual's variance (samples ``keep``) that a
    sinusoid explains, and its (2, 2) coefficients (cos, sin rows; world x, y columns). The
    trend is projected out of both the residual and the sinusoids (Frisch-Waugh), so every
    period is one 2 x 2 solve."""
    tk, rk, ts = trend[keep], res[keep], t[keep]
    q, _ = np.linalg.qr(tk)
    r = rk - q @ (q.T @ rk)
    w = 2.0 * np.pi / periods
    s = np.concatenate([np.cos(np.outer(ts, w)), np.sin(np.outer(ts, w))], axis=1)  # (n, 2F)
    s = (s - q @ (q.T @ s)).reshape(len(ts), 2, len(w)).transpose(0, 2, 1)  # (n, F, 2)
    sts = np.einsum("nfa,nfb->fab", s, s)
    str_ = np.einsum("nfa,nx->fax", s, r)
    coef = np.linalg.solve(sts + 1e-12 * np.eye(2), str_)  # (F, 2, 2)
    sst = float(np.sum(r**2))
    gain = np.einsum("fax,fax->f", coef, str_)
    return gain / max(sst, 1e-300), coef


def fit_surge(
    t: F64,
    res: F64,
    period_range_s: tuple[float, float] = (3.0, 30.0),
    trend_s: float = 300.0,
) -> SurgeFit | None:
    """The sinusoid (period within ``period_range_s``, seconds) that explains most of ``res``
    ((n, 2) m/s at times ``t`` seconds, gaps allowed) beside a slow trend (the current:
    Legendre polynomials, one degree per ``trend_s``): a grid of frequencies spaced an eighth
    of the record's resolution, refined to a sixty-fourth around the best, then refitted
    without the samples more than six times the median residual off (VO pairs whose geometry
    failed). None
    with fewer than 10 samples or a record shorter than two of the shortest periods."""
    if len(t) < 10:
        return None
    span = float(t[-1] - t[0])
    lo, hi = period_range_s
    hi = min(hi, span / 2.0)
    if hi <= lo:
        return None
    trend = _trend_basis(t, trend_s)
    keep = np.ones(len(t), dtype=bool)
    df = 1.0 / (8.0 * span)
    freqs = np.arange(1.0 / hi, 1.0 / lo + df, df)
    period = float("nan")
    for it in range(2):
        ex, _ = _explained(t, res, trend, keep, 1.0 / freqs)
        f0 = freqs[int(np.argmax(ex))]
        fine = np.linspace(f0 - df, f0 + df, 17)
        fine = fine[(fine >= 1.0 / hi) & (fine <= 1.0 / lo)]
        ex2, coef2 = _explained(t, res, trend, keep, 1.0 / fine)
        i = int(np.argmax(ex2))
        period = float(1.0 / fine[i])
        _, after = _lsq(np.column_stack([trend, surge_basis(t, period)]), res, keep)
        if it == 0:  # refit without the pairs whose geometry failed
            norm = np.linalg.norm(after, axis=1)
            keep = norm <= 6.0 * float(np.median(norm))
    _, base = _lsq(trend, res, keep)
    return SurgeFit(
        period_s=period,
        a=np.asarray(coef2[i][0], dtype=np.float64),
        d=np.asarray(coef2[i][1], dtype=np.float64),
        explained=float(ex2[i]),
        rms_before=float(np.sqrt(np.mean(np.sum(base[keep] ** 2, axis=1)))),
        rms_after=float(np.sqrt(np.mean(np.sum(after[keep] ** 2, axis=1)))),
        n=int(keep.sum()),
    )
