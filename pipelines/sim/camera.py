"""Pinhole cameras: intrinsics, the camera-to-body rotations ``R_bc`` of docs/conventions.md,
and per-pixel ray directions (OpenCV camera frame: x right, y down, z along the optical axis)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipelines.sim.config import CameraConfig

__all__ = ["PinholeCamera", "R_BC", "intrinsics"]

#: Camera-to-body rotations (columns are the camera axes in body FLU coordinates).
R_BC: dict[str, np.ndarray] = {
    "front": np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
    "down": np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
}


def intrinsics(config: CameraConfig) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` pixels: square pixels, ``fx = (W/2) / tan(hfov/2)``, principal point
    at the image centre ``((W-1)/2, (H-1)/2)`` (pixel centres at integer coordinates)."""
    fx = (config.width / 2.0) / math.tan(math.radians(config.hfov_deg) / 2.0)
    return fx, fx, (config.width - 1) / 2.0, (config.height - 1) / 2.0


@lru_cache(maxsize=32)
def _camera_rays(config: CameraConfig, stride: int) -> np.ndarray:
    fx, fy, cx, cy = intrinsics(config)
    u = np.arange(0, config.width, stride, dtype=np.float64)
    v = np.arange(0, config.height, stride, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    d = np.stack([(uu - cx) / fx, (vv - cy) / fy, np.ones_like(uu)], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d.setflags(write=False)
    return d


@dataclass(frozen=True)
class PinholeCamera:
    """A named camera ('front' or 'down') with its configuration."""

    name: str
    config: CameraConfig

    @classmethod
    def make(cls, name: str, config: CameraConfig) -> PinholeCamera:
        if name not in R_BC:
            raise ValueError(f"camera must be 'front' or 'down', got {name!r}")
        return cls(name, config)

    @property
    def R_bc(self) -> np.ndarray:
        return R_BC[self.name]

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        fx, fy, cx, cy = intrinsics(self.config)
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def camera_rays(self, stride: int = 1) -> np.ndarray:
        """Unit ray directions (H*W, 3) in the camera frame, row-major over pixels."""
        return _camera_rays(self.config, stride)

    def world_rays(self, R_wb: np.ndarray, stride: int = 1) -> np.ndarray:
        """Unit ray directions (H*W, 3) in the world frame for body-to-world rotation R_wb."""
        R_wc = np.asarray(R_wb) @ self.R_bc
        out: np.ndarray = self.camera_rays(stride) @ R_wc.T
        return out

    def pixel_angle(self) -> float:
        """Angle subtended by one pixel (rad), for texture level of detail."""
        return 1.0 / intrinsics(self.config)[0]
