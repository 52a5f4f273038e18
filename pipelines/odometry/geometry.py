"""Frames and small rotation helpers (numpy). Quaternions are scalar first (w, x, y, z)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "R_BC_DOWN",
    "R_BC_FRONT",
    "quat_from_matrix",
    "matrix_from_quat",
    "triad",
    "yaw_of",
    "cam_to_body_motion",
]

F64 = NDArray[np.float64]

#: down camera to body (columns: camera x, y, z in body FLU), docs/conventions.md
R_BC_DOWN: F64 = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_BC_FRONT: F64 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def quat_from_matrix(r: F64) -> F64:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z), w >= 0."""
    q = Rotation.from_matrix(np.asarray(r, dtype=float).reshape(-1, 3, 3)).as_quat()  # xyzw
    q = np.concatenate([q[:, 3:], q[:, :3]], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(*np.shape(r)[:-2], 4)


def matrix_from_quat(q: F64) -> F64:
    """(..., 4) quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    m = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], axis=1)).as_matrix()
    out: F64 = m.reshape(*np.shape(q)[:-1], 3, 3) if q.shape[0] > 1 else m[0]
    return out


def triad(f_body: F64, m_body: F64, b_world: F64) -> F64:
    """Body-to-world rotations from specific force and magnetic field (TRIAD, gravity first).

    ``f_body`` (n, 3) accelerometer (points up in the body when at rest), ``m_body`` (n, 3)
    hard-iron-corrected field, ``b_world`` (3,) earth field in the world frame (ENU).
    Returns (n, 3, 3) ``R_wb``.
    """
    f = np.atleast_2d(f_body).astype(float)
    m = np.atleast_2d(m_body).astype(float)
    up = np.array([0.0, 0.0, 1.0])
    b = np.asarray(b_world, dtype=float)

    def frame(a: F64, c: F64) -> F64:
        t1 = a / np.linalg.norm(a, axis=-1, keepdims=True)
        t2 = np.cross(t1, c)
        t2 /= np.linalg.norm(t2, axis=-1, keepdims=True)
        t3 = np.cross(t1, t2)
        return np.stack([t1, t2, t3], axis=-1)  # columns

    w = frame(np.broadcast_to(up, f.shape), np.broadcast_to(b, f.shape))
    bf = frame(f, m)
    out: F64 = np.einsum("nij,nkj->nik", w, bf)
    return out


def yaw_of(r: F64) -> F64:
    """Heading (rad, anticlockwise from east) of body-to-world rotations (..., 3, 3)."""
    r = np.asarray(r)
    return np.arctan2(r[..., 1, 0], r[..., 0, 0])


def cam_to_body_motion(r_c: F64, t_c: F64, r_bc: F64 = R_BC_DOWN) -> tuple[F64, F64]:
    """A camera's relative motion T_c0c1 (rotation, translation) -> the body's T_b0b1.

    Camera and body share their origin (lever arms ignored), so T_b0b1 = T_bc T_c0c1 T_bc^-1.
    """
    return r_bc @ r_c @ r_bc.T, r_bc @ t_c
