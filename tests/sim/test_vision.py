"""The simulator's own images: trackable over coral, not over sand; two down views obey
epipolar geometry (the essential matrix recovers the true direction of motion)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from pipelines.sim import CameraConfig, PinholeCamera, World, render, rotation
from pipelines.sim.render import encode_jpeg


def _spot(world: World, coral: bool) -> tuple[float, float]:
    """A point well inside coral (or sand far from any coral or rock), away from the edges."""
    from scipy import ndimage

    a = world.attrs.reshape(world.n, world.n, 4)
    mask = (a[..., 1] > 0.5) if coral else (a[..., 1] + a[..., 2] < 0.01)
    inner = ndimage.binary_erosion(mask, iterations=int(3.0 / world.cell))
    ys, xs = np.nonzero(inner)
    ok = world.inside(xs * world.cell, ys * world.cell, 15.0)
    i = np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 2]
    return float(xs[i] * world.cell), float(ys[i] * world.cell)


def _down_frames(world: World, xy: tuple[float, float], shift: float, yaw: float = 0.4):
    cam = PinholeCamera.make("down", CameraConfig())
    rng = np.random.default_rng(0)
    z = float(world.height(*xy)) + 1.5
    R = rotation(yaw, 0.0)
    fwd = R[:, 0]
    p0 = np.array([xy[0], xy[1], z])
    p1 = p0 + shift * fwd
    imgs = []
    for p in (p0, p1):
        img = render(world, cam, p, R, rng, 1.5).image
        imgs.append(cv2.imdecode(np.frombuffer(encode_jpeg(img, 90), np.uint8), 0))
    return cam, imgs, R, p0, p1


def _tracks(a: np.ndarray, b: np.ndarray) -> int:
    pts = cv2.goodFeaturesToTrack(a, maxCorners=400, qualityLevel=0.01, minDistance=5)
    if pts is None:
        return 0
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(15, 15), maxLevel=2)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, winSize=(15, 15), maxLevel=2)
    good = (st.ravel() == 1) & (st2.ravel() == 1)
    good &= np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < 0.5
    return int(good.sum())


def test_tracks_over_coral_not_over_sand(calm_world: World) -> None:
    step = 0.41 / 15  # one down frame at the cruise speed
    _, coral, *_ = _down_frames(calm_world, _spot(calm_world, True), step)
    _, sand, *_ = _down_frames(calm_world, _spot(calm_world, False), step)
    n_coral = _tracks(*coral)
    n_sand = _tracks(*sand)
    assert n_coral >= 100, n_coral
    assert n_sand < 0.3 * n_coral, (n_sand, n_coral)


def test_essential_matrix_recovers_direction_of_motion(calm_world: World) -> None:
    cam, (a, b), R, p0, p1 = _down_frames(calm_world, _spot(calm_world, True), 0.25)
    pts = cv2.goodFeaturesToTrack(a, maxCorners=500, qualityLevel=0.01, minDistance=4)
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(21, 21), maxLevel=3)
    ok = st.ravel() == 1
    p_a, p_b = pts.reshape(-1, 2)[ok], nxt.reshape(-1, 2)[ok]
    K = cam.K
    E, inl = cv2.findEssentialMat(p_a, p_b, K, method=cv2.RANSAC, prob=0.999, threshold=0.5)
    _, R_rel, t, _ = cv2.recoverPose(E, p_a, p_b, K, mask=inl)
    # x_b = R_rel x_a + t: camera b's centre in camera a's frame is -R_rel^T t
    est = -(R_rel.T @ t).ravel()
    R_wc = R @ cam.R_bc
    true = R_wc.T @ (p1 - p0)
    cosang = float(est @ true / np.linalg.norm(est) / np.linalg.norm(true))
    assert math.degrees(math.acos(min(1.0, cosang))) < 5.0


def test_two_views_see_the_same_3d_points(calm_world: World) -> None:
    """Parallax: a terrain point found by a pixel of view A projects into view B (moved and
    turned) at a pixel whose ray hits the same point, at the distance the geometry says."""
    xy = _spot(calm_world, True)
    cam = PinholeCamera.make("down", CameraConfig())
    z = float(calm_world.height(*xy)) + 1.5
    Ra, Rb = rotation(0.2, 0.0), rotation(0.35, 0.1)
    ca = np.array([xy[0], xy[1], z])
    cb = ca + np.array([0.3, 0.1, 0.05])
    da = render(calm_world, cam, ca, Ra).distance
    db = render(calm_world, cam, cb, Rb).distance
    rng = np.random.default_rng(3)
    v, u = rng.integers(10, 110, 200), rng.integers(10, 150, 200)
    rays = cam.world_rays(Ra).reshape(120, 160, 3)[v, u]
    P = ca + rays * da[v, u][:, None]
    pc = (P - cb) @ (Rb @ cam.R_bc)  # camera-b coordinates (row vectors)
    uv = pc @ cam.K.T
    ub, vb = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    inside = (ub > 1) & (ub < 158) & (vb > 1) & (vb < 118)
    assert inside.sum() > 100
    got = db[np.round(vb[inside]).astype(int), np.round(ub[inside]).astype(int)]
    want = np.linalg.norm(P[inside] - cb, axis=1)
    close = np.abs(got - want) < 0.05
    assert close.mean() > 0.85, close.mean()
    # and a point straight below is at the altitude
    centre = render(calm_world, cam, ca, rotation(0.0, 0.0)).distance[60, 80]
    assert abs(centre - 1.5) < 0.05
