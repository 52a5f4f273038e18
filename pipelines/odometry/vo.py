"""Monocular visual odometry on the downward camera (OpenCV), pure: images in, keyframes out.

Per frame: KLT tracks (calcOpticalFlowPyrLK, forward-backward checked). A keyframe is taken
when the median parallax since the last keyframe reaches ``min_parallax_px`` or after
``max_keyframe_gap_s``. Where the tracks thin out (sand, open water) the last keyframe, if its
own motion is unknown anyway, is moved forward to the current frame and features are detected
afresh ("re-anchoring"), so featureless stretches yield one untracked keyframe per
``max_keyframe_gap_s`` rather than one per frame.

At a keyframe: essential matrix with RANSAC (findEssentialMat) for the inliers; with a gyro
rotation prior (the usual case) the rotation IS the gyro's and only the translation direction
is solved (t is orthogonal to (R x1) x x2 for every inlier; the sign from cheirality), which
removes the rotation error that otherwise biases the triangulated depths of a small-parallax
pair; without one, recoverPose. That direction (the algebraic least squares over the epipolar
planes) is then refined to the least robust Sampson distance (:func:`refine_translation`,
Cauchy at ``translation_refine_px``): the algebraic fit weights every track alike, and its
error (on a surge log p99 3.8 deg, a median 2.7 deg over a stretch of rising terrain, mostly
toward the optical axis) tilts the pair's depths across the image; the unit ratios of scale.py
rest on the tracks two pairs share, which lie off the image centre, so the tilt biases them.
Refined: p99 2.3 deg, 0.8 deg over that stretch.

Inliers are triangulated in the camera frame of the new keyframe. Each tracked pair has its
own unit: ``|t_cam| = 1`` (the pair's baseline) and its points in baselines, so the metric
scale of every pair comes from the sonar (no scale chaining of the motion, which drifted by a
factor 2 over 30 keyframes on the simulator's logs); the points keep their track ids so that
scale.py can relate the units of neighbouring pairs for its smoothing window, and every live
track's pixel position can be kept per keyframe for bundle.py, which re-solves each pair inside
a window of its neighbours (opt-in: ``VOConfig.bundle_window``) before the sonar scale.
``tracked`` is False where the motion could not be estimated honestly (too few tracks, inliers
or parallax): over sand VO says so.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from pipelines.odometry.config import VOConfig

__all__ = [
    "VOKeyframes",
    "VisualOdometry",
    "decode_gray",
    "refine_translation",
    "run_vo",
    "sampson_distances",
    "translation_direction",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

_LK = dict(
    winSize=(15, 15),
    maxLevel=2,
    criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
)


def decode_gray(data: bytes) -> NDArray[np.uint8]:
    """JPEG/PNG bytes -> grey uint8 image."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError("image bytes do not decode")
    return np.asarray(img, dtype=np.uint8)


def _skew(t: F64) -> F64:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def translation_direction(r: F64, u1: F64, u2: F64) -> F64:
    """Unit translation (sign undetermined) of ``x_k = r x_{k-1} + t`` from correspondences
    ``u1`` -> ``u2`` (homogeneous normalised, (n, 3)) with the rotation known: ``t`` is
    orthogonal to every epipolar-plane normal ``(r u1) x u2``; the least-squares null vector
    of the normalised normals."""
    nrm = np.cross(u1 @ r.T, u2)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    out: F64 = np.linalg.svd(nrm)[2][-1]
    return out


def sampson_distances(t: F64, r: F64, u1: F64, u2: F64) -> F64:
    """Sampson distance (normalised image units) of each correspondence ``u1`` (camera k-1)
    -> ``u2`` (camera k), homogeneous normalised coordinates (n, 3), under ``x_k = r x_{k-1}
    + t``: the first-order distance to the epipolar constraint ``u2^T [t]x r u1 = 0``."""
    e = _skew(np.asarray(t, float)) @ r
    ex1, etx2 = u1 @ e.T, u2 @ e
    num = np.sum(u2 * ex1, axis=1)
    den = np.sqrt(ex1[:, 0] ** 2 + ex1[:, 1] ** 2 + etx2[:, 0] ** 2 + etx2[:, 1] ** 2)
    out: F64 = num / np.maximum(den, 1e-12)
    return out


def refine_translation(t0: F64, r: F64, u1: F64, u2: F64, focal_px: float, scale_px: float) -> F64:
    """The unit translation ``t`` (``x_k = r x_{k-1} + t``, rotation ``r`` held) that
    minimises the Cauchy-robust sum of squared Sampson distances in pixels (``scale_px``: the
    loss's scale), started from ``t0`` and kept on the sphere by a tangent-plane
    parametrisation. Returns ``t0`` (normalised) where the refinement fails."""
    t0 = np.asarray(t0, float) / np.linalg.norm(t0)
    e1 = np.cross(t0, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(t0, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t0, e1)

    def at(ab: F64) -> F64:
        t = t0 + ab[0] * e1 + ab[1] * e2
        out: F64 = t / np.linalg.norm(t)
        return out

    def res(ab: F64) -> F64:
        out: F64 = focal_px * sampson_distances(at(ab), r, u1, u2)
        return out

    try:
        sol = least_squares(res, np.zeros(2), loss="cauchy", f_scale=scale_px)
    except (ValueError, np.linalg.LinAlgError):  # residuals not finite at the start
        return t0
    t = at(sol.x)
    return t if np.all(np.isfinite(t)) else t0


@dataclass
class VOKeyframes:
    """Keyframes; row k's motion is from keyframe k-1 to k (row 0: none, tracked False).

    ``r_cam[k]``, ``t_cam[k]``: pose of camera k in camera k-1's frame (OpenCV camera axes),
    translation in odometry units. ``points[k]``: triangulated inliers in camera k's frame
    (units), or an empty (0, 3) array.
    """

    t_ns: I64
    frame_idx: I64
    tracked: NDArray[np.bool_]
    n_tracks: NDArray[np.int32]
    n_inliers: NDArray[np.int32]
    segment: NDArray[np.int32]
    r_cam: F64
    t_cam: F64
    points: list[F64] = field(default_factory=list)
    #: track id of each row of ``points[k]`` (a track keeps its id across keyframes, so the
    #: points of pairs k and k+1 with one id are one scene point seen in both units)
    point_ids: list[I64] = field(default_factory=list)
    #: every live track at keyframe k (ids, and pixel positions (n, 2) in its image): the
    #: observations a multi-view refinement (bundle.py) solves over; kept only where
    #: ``VOConfig.bundle_window`` asks for one (empty lists otherwise)
    obs_ids: list[I64] = field(default_factory=list)
    obs_px: list[F64] = field(default_factory=list)
    #: standard errors of the log unit ratios to use instead of the points' own scatter
    #: (bundle.py sets the two-view pairs': neighbouring windows share their observations, so
    #: the refined points' scatter understates the ratios' error); None: the points' own
    ratio_sigma: F64 | None = None

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


class VisualOdometry:
    """Streaming VO: feed frames in time order with :meth:`push`, then :meth:`result`."""

    def __init__(
        self,
        k: F64,
        config: VOConfig = VOConfig(),  # noqa: B008
        rotation_prior: Callable[[int, int], F64] | None = None,
    ) -> None:
        self.k = np.asarray(k, dtype=float)
        self.rotation_prior = rotation_prior
        self.cfg = config
        self._prev: NDArray[np.uint8] | None = None
        self._pts = np.zeros((0, 2), np.float32)  # current positions of live tracks
        self._kf_pts = np.zeros((0, 2), np.float32)  # their positions at the last keyframe
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0
        self._kf_t: int | None = None
        self._segment = -1
        self._last_tracked = False
        self._rows: list[tuple[int, int, bool, int, int, int, F64, F64, F64, I64]] = []
        self._obs: list[tuple[I64, F64]] = []

    # -- features -------------------------------------------------------------------
    def _detect(self, img: NDArray[np.uint8]) -> None:
        c = self.cfg
        need = c.max_corners - len(self._pts)
        if need <= 0:
            return
        mask = np.full(img.shape, 255, np.uint8)
        for x, y in self._pts:
            cv2.circle(mask, (int(x), int(y)), int(c.min_distance_px * 2), 0, -1)
        corners = cv2.goodFeaturesToTrack(
            img, need, c.quality_level, c.min_distance_px, mask=mask, blockSize=3
        )
        if corners is None:
            return
        corners = corners.reshape(-1, 2)
        if c.min_eigenvalue > 0:
            eig = cv2.cornerMinEigenVal(img.astype(np.float32) / 255.0, 3)
            keep = eig[corners[:, 1].astype(int), corners[:, 0].astype(int)] >= c.min_eigenvalue
            corners = corners[keep]
        ids = np.arange(self._next_id, self._next_id + len(corners))
        self._next_id += len(corners)
        self._pts = np.vstack([self._pts, corners]).astype(np.float32)
        self._kf_pts = np.vstack([self._kf_pts, corners]).astype(np.float32)
        self._ids = np.concatenate([self._ids, ids])

    def _track(self, img: NDArray[np.uint8]) -> None:
        if self._prev is None or len(self._pts) == 0:
            return
        p0 = self._pts.reshape(-1, 1, 2)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(self._prev, img, p0, None, **_LK)  # type: ignore[call-overload]
        pb, st2, _ = cv2.calcOpticalFlowPyrLK(img, self._prev, p1, None, **_LK)  # type: ignore[call-overload]
        fb = np.linalg.norm((pb - p0).reshape(-1, 2), axis=1)
        h, w = img.shape
        q = p1.reshape(-1, 2)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < 0.7)
        ok &= (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
        self._pts, self._kf_pts, self._ids = q[ok], self._kf_pts[ok], self._ids[ok]

    # -- keyframes ------------------------------------------------------------------
    def push(self, t_ns: int, frame_idx: int, img: NDArray[np.uint8]) -> None:
        """Process one frame (grey uint8)."""
        c = self.cfg
        self._track(img)
        self._prev = img
        if self._kf_t is None:
            self._keyframe(t_ns, frame_idx, img, first=True)
            return
        par = (
            float(np.median(np.linalg.norm(self._pts - self._kf_pts, axis=1)))
            if len(self._pts)
            else 0.0
        )
        gap = (t_ns - self._kf_t) * 1e-9
        # too few tracks to ever measure the motion from the last keyframe, whose own motion
        # is unknown: move it here (within the gap limit) and detect afresh
        if (
            len(self._pts) < c.min_tracks
            and not self._rows[-1][2]
            and len(self._rows) > 1
            and (t_ns - self._rows[-2][0]) * 1e-9 <= c.max_keyframe_gap_s
        ):
            self._rows.pop()
            if self._obs:
                self._obs.pop()
            self._keyframe(t_ns, frame_idx, img, first=True)
            return
        if par >= c.min_parallax_px or gap >= c.max_keyframe_gap_s or len(self._pts) < c.min_tracks:
            self._keyframe(t_ns, frame_idx, img, parallax=par)

    def _keyframe(
        self, t_ns: int, frame_idx: int, img: NDArray[np.uint8], *, first: bool = False,
        parallax: float = 0.0,
    ) -> None:  # fmt: skip
        c = self.cfg
        n = len(self._pts)
        eye, zero, empty = np.eye(3), np.zeros(3), np.zeros((0, 3))
        row = (t_ns, frame_idx, False, n, 0, -1, eye, zero, empty, np.zeros(0, np.int64))
        if not first and n >= c.min_tracks and parallax >= 0.5 * c.min_parallax_px:
            prior = (
                self.rotation_prior(self._kf_t, t_ns)
                if self.rotation_prior is not None and self._kf_t is not None
                else None
            )
            res = self._motion(prior)
            if res is not None:
                r_cam, t_cam, pts_k, ids_k, n_in = res
                if not self._last_tracked:
                    self._segment += 1
                row = (t_ns, frame_idx, True, n, n_in, self._segment, r_cam, t_cam, pts_k, ids_k)
        self._last_tracked = bool(row[2])
        self._rows.append(row)
        self._kf_t = t_ns
        self._kf_pts = self._pts.copy()
        self._detect(img)
        if c.bundle_window >= 3:  # what bundle.py solves over (else not kept: memory)
            self._obs.append((self._ids.copy(), self._pts.astype(np.float64)))

    def _motion(self, prior: F64 | None) -> tuple[F64, F64, F64, I64, int] | None:
        """Relative motion (unit translation); ``prior``: camera k in camera k-1 rotation from
        the gyro, if any. Returns (R, t, points in camera k, their track ids, inliers) or None.
        """
        c = self.cfg
        a = self._kf_pts.astype(np.float64)
        b = self._pts.astype(np.float64)
        e, mask = cv2.findEssentialMat(
            a, b, self.k, method=cv2.RANSAC, prob=0.999, threshold=c.ransac_threshold_px
        )
        if e is None or mask is None or e.shape[0] < 3:
            return None
        if prior is None:
            n_in, r, t, mask2 = cv2.recoverPose(e[:3], a, b, self.k, mask=mask.copy())
        else:
            r = prior.T  # x_k = R x_{k-1}
            m = mask.ravel() > 0
            if m.sum() < 8:
                return None
            ka = np.linalg.inv(self.k)
            u1 = (np.c_[a, np.ones(len(a))] @ ka.T)[m]
            u2 = (np.c_[b, np.ones(len(b))] @ ka.T)[m]
            t_dir = translation_direction(r, u1, u2)
            if c.translation_refine_px > 0:
                t_dir = refine_translation(t_dir, r, u1, u2, float(self.k[0, 0]),
                                           c.translation_refine_px)  # fmt: skip
            n_in, r2, t, mask2 = cv2.recoverPose(_skew(t_dir) @ r, a, b, self.k, mask=mask.copy())
            ang = np.degrees(np.linalg.norm(cv2.Rodrigues(r2 @ r.T)[0]))
            if ang > c.max_rotation_disagreement_deg:
                return None  # the twin rotation won: the data contradict the gyro
        inl = mask2.ravel() > 0
        if n_in < c.min_inliers or n_in < c.min_inlier_ratio * len(a):
            return None
        # x_k = r x_{k-1} + t ; triangulate in camera k-1, express in camera k
        p1 = self.k @ np.hstack([np.eye(3), np.zeros((3, 1))])
        p2 = self.k @ np.hstack([r, t])
        xh = cv2.triangulatePoints(p1, p2, a[inl].T, b[inl].T)
        x1 = (xh[:3] / xh[3]).T
        x2 = x1 @ r.T + t.ravel()
        good = (x1[:, 2] > 0) & (x2[:, 2] > 0) & np.all(np.isfinite(x2), axis=1)
        r_rel = np.asarray(r.T, dtype=float)  # camera k in camera k-1
        t_rel = np.asarray(-r.T @ t, dtype=float).ravel()
        pts = np.asarray(x2[good], dtype=float)
        return r_rel, t_rel, pts, np.asarray(self._ids[inl][good], np.int64), int(n_in)

    def result(self) -> VOKeyframes:
        rows = self._rows
        return VOKeyframes(
            t_ns=np.array([r[0] for r in rows], np.int64),
            frame_idx=np.array([r[1] for r in rows], np.int64),
            tracked=np.array([r[2] for r in rows], bool),
            n_tracks=np.array([r[3] for r in rows], np.int32),
            n_inliers=np.array([r[4] for r in rows], np.int32),
            segment=np.array([r[5] for r in rows], np.int32),
            r_cam=np.array([r[6] for r in rows], float).reshape(-1, 3, 3),
            t_cam=np.array([r[7] for r in rows], float).reshape(-1, 3),
            points=[r[8] for r in rows],
            point_ids=[r[9] for r in rows],
            obs_ids=[o[0] for o in self._obs],
            obs_px=[o[1] for o in self._obs],
        )


def run_vo(
    frames: Iterable[tuple[int, int, NDArray[np.uint8]]],
    k: F64,
    config: VOConfig = VOConfig(),  # noqa: B008
) -> VOKeyframes:
    """VO over ``(t_ns, frame_idx, grey image)`` in time order with intrinsics ``k`` (3x3)."""
    vo = VisualOdometry(k, config)
    for t_ns, idx, img in frames:
        vo.push(t_ns, idx, img)
    return vo.result()
