"""Sonar scale of monocular VO, as the paper's State Estimation section.

``s_hat_t = mean_{p in S_t} |p| / r_t`` with ``S_t`` the triangulated points (camera frame,
odometry units) within the sonar cone ``arccos(p.z / |p|) <= alpha`` and ``r_t`` the valid
sonar range (m) at the keyframe's time. So s is **odometry units per metre**: metres = units / s.

Every VO pair has its own unit (its baseline, see vo.py). The paper smooths over H estimates in
one unit; here each estimate is first carried into the unit of the keyframe it smooths through
the pairs' unit ratios (:func:`pair_ratios`: tracks seen by two consecutive pairs are one scene
point, measured 0.2-0.3 % median error per link on simulator logs), then the window (centred:
offline there is no lag) is averaged (:func:`smooth_scales`).

The sonar returns the NEAREST terrain in its cone while the paper averages |p| over the cone:
over flat ground at altitude h the cone mean is about 1.08 h (points uniform over the cone's
footprint), so the paper's ratio overestimates s by several percent. ``estimator='nearest'``
uses a low percentile of |p| instead, which models the sensor; 'paper' keeps the paper's mean.
Where the nearest terrain carries no VO point (a textureless rock) the estimate is too high,
never too low, for as long as the rock is in the cone (10-20 keyframes, longer than the paper's
window of 10): such estimates are invalid readings like an out-of-range one. They are found
against a wider one-sided reference (:func:`consistent_estimates` over 30 carried estimates:
the likeliest location under a model of clean, spoiled-high and rare low estimates, or the
lowest cluster holding a third of them) and dropped before the paper's mean over H = 10. Where the
rock also ends the tracks, the spoiled estimates outnumber the clean ones in any window around
them; :func:`level_consistent` then drops what breaks the level the linked run held before
(and after) them. A VO outage (untracked keyframes) ends a linked run, but tracks often survive
it: :func:`bridge_outages` links the runs on both sides through those tracks, so a short run
whose estimates are all spoiled is judged against its neighbours' level.

After the factor graph has solved, :func:`graph_referenced_scales` runs the smoothing again with
the graph's fused scale (each pair's units over the smoothed poses' displacement: sonar, IMU,
depth and speed prior together) as the judge: of the unit ratios, and of which sonar estimates
are valid readings.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipelines.odometry.config import ScaleConfig
from pipelines.odometry.vo import VOKeyframes

__all__ = [
    "bridge_outages",
    "cone_points",
    "cone_points_both_pairs",
    "consistent_estimates",
    "graph_referenced_scales",
    "level_consistent",
    "linked_runs",
    "keyframe_ratio_stats",
    "keyframe_scales",
    "pair_ratio_stats",
    "pair_ratios",
    "scale_estimate",
    "smooth_scales",
    "smooth_vo_scales",
    "sonar_at",
    "vo_scales",
]

F64 = NDArray[np.float64]


def cone_points(points_cam: F64, half_angle_rad: float) -> F64:
    """Points (n, 3, camera frame) within ``half_angle_rad`` of the optical axis (0, 0, 1)."""
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    nrm = np.linalg.norm(p, axis=1)
    ok = nrm > 0
    cosang = np.where(ok, p[:, 2] / np.where(ok, nrm, 1.0), -1.0)
    out: F64 = p[cosang >= np.cos(half_angle_rad)]
    return out


def scale_estimate(points_cam: F64, range_m: float, cfg: ScaleConfig = ScaleConfig()) -> float:  # noqa: B008
    """One estimate s_hat (units per metre), NaN without a valid range or enough cone points."""
    if not np.isfinite(range_m) or range_m <= 0:
        return float("nan")
    s = cone_points(points_cam, np.radians(cfg.half_angle_deg))
    if len(s) < cfg.min_cone_points:
        return float("nan")
    d = np.linalg.norm(s, axis=1)
    stat = np.mean(d) if cfg.estimator == "paper" else np.percentile(d, cfg.nearest_percentile)
    return float(stat / range_m)


def sonar_at(t: F64, sonar_t: F64, sonar_r: F64, max_gap_s: float) -> F64:
    """Sonar range (m) at times ``t`` (s): linear between the valid readings that bracket each
    time when both lie within ``max_gap_s``, else the nearest within ``max_gap_s``, else NaN."""
    out = np.full(len(t), np.nan)
    if len(sonar_t) == 0:
        return out
    j = np.clip(np.searchsorted(sonar_t, t), 1, max(len(sonar_t) - 1, 1))
    i = j - 1
    ta, tb = sonar_t[i], sonar_t[np.minimum(j, len(sonar_t) - 1)]
    ra, rb = sonar_r[i], sonar_r[np.minimum(j, len(sonar_r) - 1)]
    both = (t - ta <= max_gap_s) & (tb - t <= max_gap_s) & (tb > ta) & (ta <= t) & (t <= tb)
    w = np.where(both, (t - ta) / np.where(tb > ta, tb - ta, 1.0), 0.0)
    out[both] = (ra + w * (rb - ra))[both]
    da, db = np.abs(t - ta), np.abs(tb - t)
    near = np.where(da <= db, ra, rb)
    dn = np.minimum(da, db)
    rest = ~both & (dn <= max_gap_s)
    out[rest] = near[rest]
    return out


def keyframe_scales(
    points: list[F64],
    tracked: NDArray[np.bool_],
    range_m: F64,
    cfg: ScaleConfig = ScaleConfig(),  # noqa: B008
) -> F64:
    """s_hat per keyframe (units of that pair per metre): NaN where untracked or no estimate."""
    out = np.full(len(points), np.nan)
    for k in np.flatnonzero(tracked):
        out[k] = scale_estimate(points[k], float(range_m[k]), cfg)
    return out


def _into_previous_camera(pts: F64, r_cam: F64, t_cam: F64) -> F64:
    """Points of camera k+1 (its pair's units) in camera k: ``x_k = r_cam x_{k+1} + t_cam``."""
    out: F64 = pts @ r_cam.T + t_cam
    return out


def pair_ratios(
    points: list[F64],
    point_ids: list[NDArray[np.int64]],
    tracked: NDArray[np.bool_],
    r_cam: F64,
    t_cam: F64,
    min_shared: int = 10,
) -> F64:
    """Unit ratio ``rho[k] = s_k / s_{k-1}`` of consecutive tracked pairs (NaN elsewhere).

    Pair k's points lie in camera k in units of pair k; pair k+1's points, moved into camera
    k with pair k+1's motion (``x_k = r_cam[k+1] x_{k+1} + t_cam[k+1]``), are in units of pair
    k+1. A track in both is one scene point, so its distance ratio is the ratio of the units:
    the median of the log ratios over the shared tracks (at least ``min_shared``).
    """
    return pair_ratio_stats(points, point_ids, tracked, r_cam, t_cam, min_shared)[0]


def pair_ratio_stats(
    points: list[F64],
    point_ids: list[NDArray[np.int64]],
    tracked: NDArray[np.bool_],
    r_cam: F64,
    t_cam: F64,
    min_shared: int = 10,
) -> tuple[F64, F64]:
    """:func:`pair_ratios` and the standard error of each log ratio (the shared tracks' MAD
    scaled to a sigma, over the square root of their number; NaN where no ratio)."""
    n = len(points)
    out = np.full(n, np.nan)
    sig = np.full(n, np.nan)
    for k in range(1, n - 1):
        if not (tracked[k] and tracked[k + 1]):
            continue
        ia, ib = point_ids[k], point_ids[k + 1]
        if len(ia) < min_shared or len(ib) < min_shared:
            continue
        common, ja, jb = np.intersect1d(ia, ib, assume_unique=True, return_indices=True)
        if len(common) < min_shared:
            continue
        a = points[k][ja]
        b = _into_previous_camera(points[k + 1][jb], r_cam[k + 1], t_cam[k + 1])
        da, db = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        ok = (da > 0) & (db > 0) & (b[:, 2] > 0)
        if ok.sum() < min_shared:
            continue
        med, se = _median_log_ratio(np.log(db[ok] / da[ok]), int(ok.sum()))
        out[k + 1], sig[k + 1] = float(np.exp(med)), se
    return out, sig


def keyframe_ratio_stats(kf: VOKeyframes, min_shared: int = 10) -> tuple[F64, F64]:
    """:func:`pair_ratio_stats` of the keyframes' pairs, the standard errors taken from
    ``kf.ratio_sigma`` where it holds one (bundle.py: the two-view pairs')."""
    rho, sig = pair_ratio_stats(kf.points, kf.point_ids, kf.tracked, kf.r_cam, kf.t_cam,
                                min_shared)  # fmt: skip
    if kf.ratio_sigma is not None:
        sig = np.where(np.isfinite(kf.ratio_sigma), kf.ratio_sigma, sig)
    return rho, sig


def _median_log_ratio(lr: F64, n: int) -> tuple[float, float]:
    """Median of the log ratios ``lr`` and its standard error: their MAD scaled to a sigma,
    over the square root of ``n``, the number of independent tracks behind them."""
    med = float(np.median(lr))
    return med, 1.4826 * float(np.median(np.abs(lr - med))) / float(np.sqrt(n))


def bridge_outages(
    kf: VOKeyframes,
    rho: F64,
    rho_sig: F64,
    min_shared: int = 10,
    max_sigma: float = 0.02,
    max_points: int = 200,
) -> tuple[F64, F64]:
    """``rho`` and ``rho_sig`` with the linked runs on both sides of each VO outage joined.

    Where tracked pairs a and b have only untracked keyframes between them (no motion, so no
    :func:`pair_ratio_stats` link), tracks that survive the outage are one scene point in both
    pairs' points. Their motion across it is unknown, but the distances between two such
    points are rigid: ``rho[b] = s_b / s_a`` is the median of the log ratios of those
    distances (pairs among at least ``min_shared`` shared tracks, the first ``max_points`` by
    id), kept where its standard error (the MAD over the square root of the number of tracks)
    is at most ``max_sigma``; the untracked keyframes between get ``rho`` 1 (no estimate of
    theirs is carried). A short run whose every sonar estimate is spoiled is then judged
    against the levels of its neighbours. ``max_sigma`` 0: unchanged copies.
    """
    rho, sig = rho.copy(), rho_sig.copy()
    if max_sigma <= 0:
        return rho, sig
    idx = np.flatnonzero(kf.tracked)
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if b == a + 1:
            continue
        _, ja, jb = np.intersect1d(kf.point_ids[a], kf.point_ids[b], assume_unique=True,
                                   return_indices=True)  # fmt: skip
        if len(ja) < min_shared:
            continue
        pa, pb = kf.points[a][ja[:max_points]], kf.points[b][jb[:max_points]]
        i, j = np.triu_indices(len(pa), 1)
        da = np.linalg.norm(pa[i] - pa[j], axis=1)
        db = np.linalg.norm(pb[i] - pb[j], axis=1)
        ok = (da > 0) & (db > 0)
        if not ok.any():
            continue
        med, se = _median_log_ratio(np.log(db[ok] / da[ok]), len(pa))
        if se > max_sigma:
            continue
        rho[a + 1 : b], sig[a + 1 : b] = 1.0, 0.0
        rho[b], sig[b] = float(np.exp(med)), se
    return rho, sig


def _safe_log(x: F64) -> F64:
    """Natural log where ``x`` is finite and positive, NaN elsewhere."""
    ok = np.isfinite(x) & (x > 0)
    out: F64 = np.where(ok, np.log(np.where(ok, x, 1.0)), np.nan)
    return out


def _shorth_location(c: F64, tol: float) -> tuple[float, int]:
    """Location of sorted-or-not log estimates ``c``: the shortest interval holding half of
    them (the shorth), then the mean of those within ``tol`` of its midpoint-mean. Returns
    (location, number of supporting estimates)."""
    c = np.sort(c)
    n = len(c)
    m = max(int(np.ceil(0.5 * n)), 1)
    if n <= 2:
        v = float(np.median(c))
    else:
        w = c[m - 1 :] - c[: n - m + 1]
        i = int(np.argmin(w))
        v = float(np.mean(c[i : i + m]))
    inl = c[np.abs(c - v) <= tol]
    return (float(np.mean(inl)) if len(inl) else v), int(len(inl))


def _lowest_mode_location(c: F64, tol: float, frac: float = 1 / 3) -> tuple[float, int]:
    """Location of log estimates ``c`` where the spoiled ones are all too high: the lowest
    interval of width ``2 tol`` holding at least ``frac`` of them, refined to the mean of those
    within ``tol`` (three times). Returns (location, number of supporting estimates)."""
    c = np.sort(c)
    n = len(c)
    hi = np.searchsorted(c, c + 2 * tol, side="right")
    count = hi - np.arange(n)
    enough = count >= max(int(np.ceil(frac * n)), 1)
    i = int(np.argmax(enough)) if enough.any() else int(np.argmax(count))
    v = float(np.mean(c[i : hi[i]]))
    for _ in range(3):
        inl = c[np.abs(c - v) <= tol]
        v = float(np.mean(inl)) if len(inl) else v
    return v, int(np.sum(np.abs(c - v) <= tol))


def _one_sided_location(
    c: F64, tol: float, sigma: float = 0.03, spoiled: float = 0.3, low: float = 0.05,
    span: float = 1.0,
) -> tuple[float, int]:  # fmt: skip
    """Location of log estimates ``c`` under a model of the spoiling: an estimate is clean
    (normal about the location, ``sigma``), spoiled (uniform over ``span`` above it, with share
    ``spoiled``) or, rarely (share ``low``), wrong low (uniform over ``span`` below). The
    location of the largest likelihood on a 0.002 grid, refined to the mean of the estimates
    within ``tol``. Unlike the lowest cluster of a third, a run of clean estimates spread wider
    than the cluster still outweighs a tight spoiled one above it: estimates below a location
    cost it dearly. Returns (location, number of supporting estimates)."""
    c = np.sort(np.asarray(c, dtype=float))
    grid = np.arange(c[0] - 3 * sigma, c[-1] + 1e-9, 0.002)
    d = c[None, :] - grid[:, None]
    clean = np.log(1 - spoiled - low) - 0.5 * (d / sigma) ** 2 - np.log(sigma * np.sqrt(2 * np.pi))
    high = np.where(d > 0, np.log(spoiled / span), -np.inf)
    ll = np.logaddexp(np.logaddexp(clean, high), np.log(low / span)).sum(axis=1)
    v = float(grid[int(np.argmax(ll))])
    inl = c[np.abs(c - v) <= tol]
    v = float(np.mean(inl)) if len(inl) else v
    return v, int(np.sum(np.abs(c - v) <= tol))


def smooth_scales(
    s_hat: F64,
    rho: F64,
    horizon: int = 10,
    statistic: str = "shorth",
    inlier_tol: float = 0.04,
    min_support: int = 1,
) -> F64:
    """The paper's smoothing over ``horizon`` estimates, every estimate first carried into one
    unit: ``s_hat[j]`` (units of pair j per metre) estimates pair k's scale as
    ``s_hat[j] * prod(rho[j+1..k])`` (``rho``: :func:`pair_ratios`).

    Offline the window is centred: the ``horizon`` estimates nearest to k (in keyframes) linked
    to it by a chain of finite ratios. ``statistic``: 'mean' (the paper's) or 'median' of the
    carried log estimates, 'shorth' (the mean of the half of them in the shortest interval,
    refined to those within ``inlier_tol`` in log) or 'lowest' (the lowest cluster holding a
    third of them, :func:`_lowest_mode_location`): both robust to the runs of estimates the
    sonar spoils by ranging on a textureless rock no VO point lies on (always too high, for
    several keyframes in a row), 'lowest' to runs of up to two thirds of the window;
    'one-sided' (:func:`_one_sided_location`) models the spoiling instead. NaN where
    no estimate is linked or fewer than ``min_support`` estimates agree with the location.
    """
    n = len(s_hat)
    out = np.full(n, np.nan)
    log_rho, log_s = _safe_log(rho), _safe_log(s_hat)
    for start, end in linked_runs(log_rho):  # runs of keyframes linked by finite ratios
        cum = np.r_[0.0, np.cumsum(log_rho[start + 1 : end])]  # log unit of k vs the run start
        ls = log_s[start:end]
        have = np.flatnonzero(np.isfinite(ls))
        for i in range(end - start) if len(have) else ():
            near = have[np.argsort(np.abs(have - i), kind="stable")[:horizon]]
            c = ls[near] - cum[near]  # carried to the run start's unit
            if statistic == "mean":
                v, support = float(np.mean(c)), len(c)
            elif statistic == "median":
                v, support = float(np.median(c)), len(c)
            elif statistic == "lowest":
                v, support = _lowest_mode_location(c, inlier_tol)
            elif statistic == "one-sided":
                v, support = _one_sided_location(c, inlier_tol)
            else:
                v, support = _shorth_location(c, inlier_tol)
            if support >= min_support:
                out[start + i] = float(np.exp(v + cum[i]))
    return out


def consistent_estimates(
    s_hat: F64,
    rho: F64,
    window: int = 30,
    tol: float = 0.05,
    inlier_tol: float = 0.04,
    min_support: int = 3,
    reference: str = "lowest",
) -> NDArray[np.bool_]:
    """Estimates that agree with their neighbourhood: within ``tol`` (log, about a fraction)
    of the lowest well-supported cluster of the ``window`` nearest carried estimates
    (:func:`smooth_scales` with 'lowest': spoiled estimates are too high; ``reference``
    'one-sided': the location under a model of clean, spoiled-high and rare low estimates,
    :func:`_one_sided_location`). Where that reference has fewer than ``min_support``
    agreeing estimates (a short linked run) an estimate is kept: there is nothing to judge it
    against. False where ``s_hat`` is NaN.
    """
    ok = np.isfinite(s_hat) & (s_hat > 0)
    ref = smooth_scales(s_hat, rho, window, reference, inlier_tol, min_support)
    have_ref = np.isfinite(ref)
    dev = np.abs(np.log(np.where(ok & have_ref, s_hat, 1.0) / np.where(have_ref, ref, 1.0)))
    out: NDArray[np.bool_] = ok & (~have_ref | (dev <= tol))
    return out


def linked_runs(log_rho: F64) -> list[tuple[int, int]]:
    """[start, end) of the runs of keyframes linked by finite unit ratios."""
    out, start, n = [], 0, len(log_rho)
    while start < n:
        end = start + 1
        while end < n and np.isfinite(log_rho[end]):
            end += 1
        out.append((start, end))
        start = end
    return out


def _follow_level(
    c: F64,
    seed: NDArray[np.bool_],
    tol: float,
    ref_n: int,
    persist: int,
    link_var: F64 | None = None,
) -> NDArray[np.bool_]:
    """One pass along carried log estimates ``c`` (NaN: none): an estimate is kept when within
    ``tol`` of the median of the last ``ref_n`` kept ones; the first three kept are the first
    three ``seed`` estimates. More than ``persist`` rejected in a row is a new level: kept.
    ``link_var[j]``: variance the carrying adds between estimates j-1 and j; ``tol`` grows by
    twice the sigma carried from the middle of the reference to the estimate."""
    keep = np.zeros(len(c), bool)
    where: list[int] = []  # the kept estimates, in order
    streak: list[int] = []
    cum_var = np.cumsum(np.nan_to_num(link_var)) if link_var is not None else None
    for j in np.flatnonzero(np.isfinite(c)):
        if len(where) < 3:
            if seed[j]:
                keep[j] = True
                where.append(int(j))
            continue
        slack = 0.0
        if cum_var is not None:
            mid = where[len(where) - 1 - min(ref_n, len(where)) // 2]
            slack = 2.0 * float(np.sqrt(max(cum_var[j] - cum_var[mid], 0.0)))
        if abs(c[j] - float(np.median(c[where[-ref_n:]]))) <= tol + slack:
            keep[j] = True
            where.append(int(j))
            streak = []
            continue
        streak.append(int(j))
        if len(streak) > persist:
            keep[streak] = True
            where.extend(streak)
            streak = []
    return keep


def level_consistent(
    s_hat: F64,
    rho: F64,
    seed: NDArray[np.bool_],
    tol: float = 0.05,
    ref_n: int = 20,
    persist: int = 40,
    rho_sigma: F64 | None = None,
    sigma_gain: float = 6.0,
) -> NDArray[np.bool_]:
    """Estimates that continue the level of the estimates before them and after them.

    Along each linked run the carried log estimates are followed forwards and backwards: an
    estimate is kept when within ``tol`` of the median of the last ``ref_n`` kept ones (started
    from the first three ``seed`` estimates, e.g. :func:`consistent_estimates`). A run of
    spoiled estimates at the end of a linked run (the textureless rock that spoils the sonar
    also ends the tracks) outnumbers the clean ones in any window around it, but it breaks the
    level that the run held before it. Kept: ``seed`` and both passes. False where NaN.
    ``rho_sigma`` (:func:`pair_ratio_stats`) times ``sigma_gain``: each link's uncertainty
    widens the tolerance of estimates carried across it (low over the terrain, a run of
    ratios is off by 2-6 % each, not all in one direction, and carries clean estimates
    outside a fixed tolerance). The ratios' errors are biased, a median 3 times their
    spread's standard error. On 10-minute surge logs, gains 4-8 gave 98.9 % within 5 % on
    seed 2 and 99.1-99.4 % on seed 8 (seed 6 unchanged); 10 and more lost seed 2's gain.
    """
    log_rho, ls = _safe_log(rho), _safe_log(s_hat)
    out = np.asarray(seed, bool) & np.isfinite(ls)
    var = None if rho_sigma is None else (sigma_gain * np.asarray(rho_sigma, float)) ** 2
    for a, b in linked_runs(log_rho):
        c = ls[a:b] - np.r_[0.0, np.cumsum(log_rho[a + 1 : b])]
        v = None if var is None else np.r_[0.0, var[a + 1 : b]]
        fwd = _follow_level(c, out[a:b], tol, ref_n, persist, v)
        vb = None if v is None else np.r_[0.0, v[1:][::-1]]
        bwd = _follow_level(c[::-1], out[a:b][::-1], tol, ref_n, persist, vb)[::-1]
        out[a:b] &= fwd & bwd
    return out


def cone_points_both_pairs(kf: VOKeyframes, k: int, rho: F64) -> F64:
    """Points in camera k in units of pair k: pair k's own and, where ``rho[k+1]`` links it,
    pair k+1's moved into camera k and divided by ``rho[k+1]``. Pair k's points miss the
    terrain that enters the image ahead (it was out of view at keyframe k-1); pair k+1 sees it.
    """
    pts = [kf.points[k]]
    if k + 1 < len(kf) and np.isfinite(rho[k + 1]) and rho[k + 1] > 0:
        nxt = _into_previous_camera(kf.points[k + 1], kf.r_cam[k + 1], kf.t_cam[k + 1])
        pts.append(nxt / rho[k + 1])
    return np.vstack(pts)


def vo_scales(kf: VOKeyframes, range_m: F64, cfg: ScaleConfig = ScaleConfig()) -> tuple[F64, F64]:  # noqa: B008
    """Sonar scale of every tracked keyframe pair (units of that pair per metre).

    Returns (raw, smoothed): raw = one estimate per keyframe (:func:`scale_estimate` over the
    points of both pairs that see keyframe k, if ``cfg.both_pairs``), smoothed =
    :func:`smooth_scales` over ``cfg.horizon`` estimates, those that disagree with a
    ``cfg.reject_window`` reference left out (:func:`consistent_estimates`; 0: none left out)
    and then those that break their linked run's level (:func:`level_consistent`, if
    ``cfg.level_ref``); raw again if ``cfg.horizon`` <= 1. The smoothing's ratios link runs
    across VO outages where tracks survive them (:func:`bridge_outages`). Both NaN where
    untracked or without an estimate.
    """
    rho, rho_sig = keyframe_ratio_stats(kf, cfg.min_shared_tracks)
    pts = (
        [
            cone_points_both_pairs(kf, k, rho) if kf.tracked[k] else kf.points[k]
            for k in range(len(kf))
        ]
        if cfg.both_pairs
        else kf.points
    )
    raw = keyframe_scales(pts, kf.tracked, range_m, cfg)
    rho, rho_sig = bridge_outages(kf, rho, rho_sig, cfg.min_shared_tracks, cfg.bridge_max_sigma)
    return raw, smooth_vo_scales(raw, rho, rho_sig, kf.tracked, cfg)


def smooth_vo_scales(
    raw: F64,
    rho: F64,
    rho_sig: F64,
    tracked: NDArray[np.bool_],
    cfg: ScaleConfig = ScaleConfig(),  # noqa: B008
) -> F64:
    """:func:`vo_scales`' smoothing of the per-keyframe estimates ``raw`` along the unit ratios
    ``rho`` (their standard errors ``rho_sig``, :func:`pair_ratio_stats`): rejection, level
    following, then the window's statistic; ``raw`` again if ``cfg.horizon`` <= 1. NaN where
    not ``tracked``."""
    if cfg.horizon <= 1:
        return raw.copy()
    use = raw
    if cfg.reject_window > 1:
        keep = consistent_estimates(raw, rho, cfg.reject_window, cfg.reject_tol, cfg.inlier_tol,
                                    cfg.reject_min_support, cfg.reject_reference)  # fmt: skip
        if cfg.level_ref > 0:
            keep = level_consistent(raw, rho, keep, cfg.reject_tol, cfg.level_ref,
                                    cfg.level_persist,
                                    rho_sig if cfg.level_sigma_gain > 0 else None,
                                    cfg.level_sigma_gain)  # fmt: skip
        use = np.where(keep, raw, np.nan)
    sm = smooth_scales(use, rho, cfg.horizon, cfg.statistic, cfg.inlier_tol, cfg.min_support)
    sm[~tracked] = np.nan
    return sm


def graph_referenced_scales(
    kf: VOKeyframes,
    raw: F64,
    first: F64,
    graph_scale: F64,
    cfg: ScaleConfig = ScaleConfig(),  # noqa: B008
) -> F64:
    """The sonar scale again (units of each pair per metre), judged against the factor graph's.

    ``graph_scale[k]``: pair k's units over the solved poses' displacement k-1 -> k. The
    graph fuses the first pass's sonar scale with the IMU, depth and speed prior, so where the
    sonar's smoothing went wrong (a unit ratio off by 4-15 %, a run of spoiled estimates that
    outvoted the clean ones) it is mostly right, and where it is locally wrong (a bad VO
    direction the robust factor let go) the sonar is. So the graph only judges:

    - a unit ratio between consecutive tracked pairs further than ``cfg.graph_link_tol`` (log)
      from the graph's own ratio ``graph_scale[k] / graph_scale[k-1]`` takes the graph's;
    - a sonar estimate is a valid reading where it lies within ``cfg.graph_gate_tol`` (log) of
      the reference, the median of the ``cfg.graph_ref_window`` nearest graph scales carried
      into its unit (a median: robust to the graph's local errors);
    - the paper's statistic over ``cfg.horizon`` estimates then runs over the valid ones, as
      :func:`smooth_scales`; where no valid estimate is linked, ``first`` (the first pass's
      scale) stands.

    NaN where not tracked.
    """
    tr = np.asarray(kf.tracked, bool)
    g = np.where(tr & np.isfinite(graph_scale) & (graph_scale > 0), graph_scale, np.nan)
    rho, sig = keyframe_ratio_stats(kf, cfg.min_shared_tracks)
    g_link = np.r_[np.nan, g[1:] / g[:-1]]
    both = np.r_[False, tr[1:] & tr[:-1]] & np.isfinite(rho) & (rho > 0) & np.isfinite(g_link)
    dev = np.abs(np.log(np.where(both, rho, 1.0) / np.where(both, g_link, 1.0)))
    off = both & (dev > cfg.graph_link_tol)
    rho = np.where(off, g_link, rho)
    rho, sig = bridge_outages(kf, rho, sig, cfg.min_shared_tracks, cfg.bridge_max_sigma)
    ref = smooth_scales(g, rho, cfg.graph_ref_window, "median", cfg.inlier_tol, 1)
    ok = np.isfinite(raw) & (raw > 0) & np.isfinite(ref)
    dev = np.abs(np.log(np.where(ok, raw, 1.0) / np.where(ok, ref, 1.0)))
    valid = np.where(ok & (dev <= cfg.graph_gate_tol), raw, np.nan)
    out = smooth_scales(valid, rho, cfg.horizon, cfg.statistic, cfg.inlier_tol, cfg.min_support)
    out = np.where(np.isfinite(out), out, first)
    out[~tr] = np.nan
    return out
