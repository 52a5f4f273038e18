"""Synthetic swims for tests and benchmarks: exact kinematics, IMU, depth, mag, VO and images.

Not the simulator (pipelines/sim): a self-contained, seeded generator whose truth is known
exactly, so each factor and the whole graph can be checked against a known answer. Frames as
docs/conventions.md: world ENU (z = -depth), body FLU, down camera R_bc = R_BC_DOWN.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from pipelines.odometry.geometry import R_BC_DOWN, triad
from pipelines.odometry.graph import GraphInputs

__all__ = ["Swim", "simulate_swim", "swim_graph_inputs", "Terrain", "render_down"]

F64 = NDArray[np.float64]
G = 9.80665
B_WORLD = np.array([0.0, 2.2e-5, -4.2e-5])


@dataclass(frozen=True)
class Swim:
    """A swim sampled at the IMU rate: truth (world) and measurements (body)."""

    t: F64  # (n,) s
    p: F64  # (n, 3) m, world
    v: F64  # (n, 3) m/s, world
    r_wb: F64  # (n, 3, 3)
    gyro: F64  # (n, 3) rad/s, body; gyro[k] holds over [t_k, t_k+1)
    accel: F64  # (n, 3) m/s^2 specific force, body
    mag: F64  # (n, 3) tesla, body (with hard iron and noise)
    depth: F64  # (n,) m (with noise)
    hard_iron: F64  # (3,)
    gyro_bias: F64
    accel_bias: F64


def simulate_swim(
    seconds: float,
    *,
    seed: int = 0,
    rate_hz: float = 100.0,
    thrust: float = 0.41,
    current_amp: float = 0.3,
    current_period_s: float = 12.0,
    noise: bool = True,
    start_depth: float = 5.0,
) -> Swim:
    """Swim at constant thrust with turns, pitch oscillations and an oscillating current.

    The discrete kinematics are exactly those of IMU preintegration (measurements constant
    over each step), so noiseless measurements integrate back to the truth.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n = int(round(seconds * rate_hz)) + 1
    t = np.arange(n) * dt
    # yaw rate: piecewise constant turns, pitch: slow oscillation, roll 0
    seg = rng.uniform(-0.15, 0.15, size=int(seconds // 8) + 2)
    yaw_rate = seg[(t // 8).astype(int)]
    yaw = np.cumsum(yaw_rate) * dt + rng.uniform(-np.pi, np.pi)
    pitch = 0.12 * np.sin(2 * np.pi * t / 20.0 + rng.uniform(0, 6))
    rot = Rotation.from_euler("ZYX", np.stack([yaw, -pitch, np.zeros(n)], axis=1))
    r_wb = rot.as_matrix()
    cdir = rng.uniform(-np.pi, np.pi)
    cur = (
        current_amp
        * np.sin(2 * np.pi * t / current_period_s)[:, None]
        * np.array([np.cos(cdir), np.sin(cdir), 0.0])
    )
    v_des = r_wb @ np.array([thrust, 0.0, 0.0]) + cur
    gyro = np.zeros((n, 3))
    acc_w = np.zeros((n, 3))
    rel = rot[:-1].inv() * rot[1:]
    gyro[:-1] = rel.as_rotvec() / dt
    gyro[-1] = gyro[-2]
    acc_w[:-1] = (v_des[1:] - v_des[:-1]) / dt
    acc_w[-1] = acc_w[-2]
    v = v_des
    p = np.zeros((n, 3))
    p[0] = [0.0, 0.0, -start_depth]
    p[1:] = p[0] + np.cumsum(v[:-1] * dt + 0.5 * acc_w[:-1] * dt * dt, axis=0)
    g_w = np.array([0.0, 0.0, -G])
    f_b = np.einsum("nji,nj->ni", r_wb, acc_w - g_w)
    hard = rng.normal(0, 3e-6, 3) if noise else np.zeros(3)
    mag = np.einsum("nji,j->ni", r_wb, B_WORLD) + hard
    depth = -p[:, 2]
    gb = rng.normal(0, 2e-3, 3) if noise else np.zeros(3)
    ab = rng.normal(0, 2e-2, 3) if noise else np.zeros(3)
    if noise:
        gyro_m = gyro + gb + rng.normal(0, 1e-3 * np.sqrt(rate_hz), (n, 3)) * 0.1
        acc_m = f_b + ab + rng.normal(0, 1e-2 * np.sqrt(rate_hz), (n, 3)) * 0.1
        mag = mag + rng.normal(0, 2e-7, (n, 3))
        depth = depth + rng.normal(0, 0.01, n)
    else:
        gyro_m, acc_m = gyro, f_b
    return Swim(
        np.asarray(t, dtype=np.float64), p, v, r_wb, gyro_m, acc_m, mag, depth, hard, gb, ab
    )


def swim_graph_inputs(
    s: Swim,
    step: int = 20,
    *,
    outage_s: tuple[float, float] | None = None,
    mag_offset: F64 | None = None,
) -> tuple[GraphInputs, F64]:
    """Graph inputs at every ``step``-th IMU sample of ``s``: VO = the true relative motion
    with a seeded 2 % scale error per pair, lost while ``outage_s[0] < t < outage_s[1]``
    (seconds); the field calibrated with the true hard iron plus ``mag_offset`` (tesla, body,
    a calibration error); a TRIAD initial attitude and a poor initial position (x = y = 0).
    Returns (inputs, true positions at the keyframes)."""
    idx = np.arange(0, len(s.t), step)
    n = len(idx)
    rng = np.random.default_rng(0)
    vo_r, vo_t, ok = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros(n, bool)
    for k in range(1, n):
        a, b = idx[k - 1], idx[k]
        vo_r[k] = s.r_wb[a].T @ s.r_wb[b]
        vo_t[k] = s.r_wb[a].T @ (s.p[b] - s.p[a]) * (1 + rng.normal(0, 0.02))
        ok[k] = outage_s is None or not (outage_s[0] < s.t[b] < outage_s[1])
    mag = s.mag[idx] - s.hard_iron - (0.0 if mag_offset is None else mag_offset)
    r0 = triad(s.accel[idx], mag, B_WORLD)
    p0 = np.zeros((n, 3))
    p0[:, 2] = -s.depth[idx]
    v0 = r0 @ np.array([0.41, 0, 0])
    inp = GraphInputs(
        s.t[idx], s.t, s.gyro, s.accel, s.depth[idx], mag, s.accel[idx], ok, vo_r, vo_t, r0,
        p0, v0,
    )  # fmt: skip
    return inp, s.p[idx]


@dataclass(frozen=True)
class Terrain:
    """A textured heightfield z = h(x, y) (world metres) for rendering the down camera."""

    seed: int = 0
    size_m: float = 60.0
    res_m: float = 0.01
    relief_m: float = 0.3
    texture: float = 1.0  # 0: flat grey sand, 1: rich coral-like texture

    def arrays(self) -> tuple[F64, F64]:
        rng = np.random.default_rng(self.seed)
        n = int(self.size_m / self.res_m)
        tex = np.zeros((n, n), np.float32)
        for cells, amp in ((n // 256, 1.0), (n // 64, 0.6), (n // 16, 0.4), (n // 4, 0.25)):
            c = rng.random((max(cells, 2), max(cells, 2))).astype(np.float32)
            tex += amp * cv2.resize(c, (n, n), interpolation=cv2.INTER_CUBIC)
        tex = (tex - tex.min()) / (np.ptp(tex) + 1e-9)
        tex = 0.5 + self.texture * (tex - 0.5)
        hc = rng.random((12, 12)).astype(np.float32)
        h = cv2.resize(hc, (n, n), interpolation=cv2.INTER_CUBIC) * self.relief_m
        return tex.astype(np.float64), h.astype(np.float64)


def render_down(
    terrain_arrays: tuple[F64, F64],
    terrain: Terrain,
    p_w: F64,
    r_wb: F64,
    k: F64,
    size: tuple[int, int] = (160, 120),
    seafloor_z: float = -7.0,
) -> NDArray[np.uint8]:
    """Ray-cast the down camera (pinhole ``k``) at body pose (p_w, r_wb) onto the terrain.

    The terrain's map origin is at world (-size/2, -size/2); its surface is
    ``seafloor_z + h(x, y)``. Returns a grey uint8 image (height, width).
    """
    tex, h = terrain_arrays
    w, hh = size
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(hh) + 0.5)
    rays_c = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1)
    rays_w = rays_c @ (r_wb @ R_BC_DOWN).T
    half = terrain.size_m / 2
    n = tex.shape[0]

    def height(x: F64, y: F64) -> F64:
        i = np.clip(((y + half) / terrain.res_m).astype(int), 0, n - 1)
        j = np.clip(((x + half) / terrain.res_m).astype(int), 0, n - 1)
        out: F64 = seafloor_z + h[i, j]
        return out

    s = (seafloor_z - p_w[2]) / rays_w[..., 2]
    for _ in range(8):  # fixed-point ray/heightfield intersection (gentle slopes)
        x = p_w[0] + s * rays_w[..., 0]
        y = p_w[1] + s * rays_w[..., 1]
        s = (height(x, y) - p_w[2]) / rays_w[..., 2]
    x = p_w[0] + s * rays_w[..., 0]
    y = p_w[1] + s * rays_w[..., 1]
    mx = ((x + half) / terrain.res_m).astype(np.float32)
    my = ((y + half) / terrain.res_m).astype(np.float32)
    img = cv2.remap(tex.astype(np.float32), mx, my, cv2.INTER_LINEAR)
    out: NDArray[np.uint8] = np.clip(img * 255.0, 0, 255).astype(np.uint8)
    return out


def synthetic_log_tables(
    log_id: str,
    seconds: float,
    *,
    seed: int = 0,
    texture: float = 1.0,
    down_hz: float = 15.0,
    front_hz: float = 6.0,
    with_sonar: bool = True,
    altitude_m: float = 1.5,
) -> dict[str, dict[str, object]]:
    """Lake tables (column dicts) of a synthetic swim: imu, depth, mag, sonar, cameras,
    frames (rendered down images, tiny front images) and ground_truth. Times start at 1e18 ns.
    """
    s = simulate_swim(seconds, seed=seed, current_amp=0.15)
    ter = Terrain(seed=seed, size_m=2 * (0.5 * seconds + 6), texture=texture, res_m=0.015)
    arr = ter.arrays()
    k = np.array([[120.0, 0, 80.0], [0, 120.0, 60.0], [0, 0, 1.0]])
    floor = s.p[0, 2] - altitude_m - ter.relief_m
    base = 10**18
    tns = base + np.round(s.t * 1e9).astype(np.int64)
    off = s.p[0, :2]
    di = np.arange(0, len(s.t), int(round(100 / down_hz)))
    imgs, sonar_r = [], []
    for i in di:
        p = s.p[i].copy()
        p[:2] -= off
        img = render_down(arr, ter, p, s.r_wb[i], k, seafloor_z=floor)
        imgs.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
        # nearest terrain within the 30 deg cone: a coarse fan of rays
        ang = np.radians(np.linspace(0, 30, 4))
        best = np.inf
        for a in ang:
            for b in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                d_c = np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)])
                d_w = s.r_wb[i] @ R_BC_DOWN @ d_c
                tt = (floor - p[2]) / d_w[2]
                for _ in range(8):
                    x, y = p[0] + tt * d_w[0], p[1] + tt * d_w[1]
                    ii = int(np.clip((y + ter.size_m / 2) / ter.res_m, 0, arr[1].shape[0] - 1))
                    jj = int(np.clip((x + ter.size_m / 2) / ter.res_m, 0, arr[1].shape[0] - 1))
                    tt = (floor + arr[1][ii, jj] - p[2]) / d_w[2]
                best = min(best, tt)
        sonar_r.append(best)
    fi = np.arange(0, len(s.t), int(round(100 / front_hz)))
    tiny = cv2.imencode(".jpg", np.zeros((12, 16), np.uint8))[1].tobytes()
    frames = {
        "log_id": log_id,
        "camera": ["down"] * len(di) + ["front"] * len(fi),
        "t_ns": np.r_[tns[di], tns[fi]],
        "frame_idx": np.r_[np.arange(len(di)), np.arange(len(fi))],
        "width": [160] * len(di) + [16] * len(fi),
        "height": [120] * len(di) + [12] * len(fi),
        "encoding": "jpeg",
        "image": imgs + [tiny] * len(fi),
    }
    si = np.arange(0, len(s.t), 10)
    mi = np.arange(0, len(s.t), 5)
    gt_p = s.p - np.r_[off, 0.0]
    q = Rotation.from_matrix(s.r_wb).as_quat()
    tables: dict[str, dict[str, object]] = {
        "imu": {"log_id": log_id, "t_ns": tns, **{c: s.gyro[:, i] for i, c in enumerate(("gx", "gy", "gz"))},
                **{c: s.accel[:, i] for i, c in enumerate(("ax", "ay", "az"))}},
        "depth": {"log_id": log_id, "t_ns": tns[si], "pressure_pa": 101325 + 1025 * G * s.depth[si],
                  "depth_m": s.depth[si]},
        "mag": {"log_id": log_id, "t_ns": tns[mi], "mx": s.mag[mi, 0], "my": s.mag[mi, 1], "mz": s.mag[mi, 2]},
        "cameras": {"log_id": log_id, "camera": ["down", "front"], "t_ns": [base, base],
                    "width": [160, 16], "height": [120, 12], "fx": [k[0, 0]] * 2, "fy": [k[1, 1]] * 2,
                    "cx": [k[0, 2]] * 2, "cy": [k[1, 2]] * 2, "distortion_model": "plumb_bob",
                    "d": [[0.0] * 5, [0.0] * 5]},
        "frames": frames,
        "ground_truth": {"log_id": log_id, "t_ns": tns, "x": gt_p[:, 0], "y": gt_p[:, 1], "z": gt_p[:, 2],
                         "qw": q[:, 3], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2]},
    }  # fmt: skip
    if with_sonar:
        r = np.asarray(sonar_r)
        tables["sonar"] = {"log_id": log_id, "t_ns": tns[di], "range_m": r, "valid": np.isfinite(r)}
    return tables
