"""The ``Replay`` backend: an environment built from the lake alone.

The observation at a simulated pose is the logged front frame nearest in position and heading
(distance ``|dp| + yaw_weight * |dyaw|``, ``dp`` horizontal; with ``z_tol_m`` set, only frames
within that depth count); when no logged frame lies within ``pos_tol_m``, ``yaw_tol_deg`` (and
``z_tol_m``) the step is out of support (counted; it ends the episode). The robot moves by
the simulator's kinematics (``pipelines.sim.robot.step_robot``, in the simulator's substeps,
with no water current: a log holds no current model); there is no terrain, so no collisions. Coral visible comes from
the world of a simulated log (rebuilt from its metadata, at the matched frame's true pose);
it is NaN for a real log.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from pipelines.closedloop.config import EpisodeConfig, MissionConfig, ReplayConfig
from pipelines.closedloop.env import NavEnv, Observation, StepOutcome, mission_from
from pipelines.closedloop.errors import ReplayError
from pipelines.closedloop.lake_io import ReplayData, read_replay_data
from pipelines.closedloop.missions import Bounds, Mission, wrap_angle
from pipelines.sim.config import RobotConfig
from pipelines.sim.robot import Current, RobotState, rotation, step_robot

__all__ = ["ReplayBackend", "ReplayEnv"]


def _cameras_of(metadata: dict[str, Any], data: ReplayData) -> tuple[Any, Any] | None:
    """The simulator's front and down camera configs of a simulated log: from the log's
    ``nav2goal.sensors`` record where it holds them (JSON ``front``/``down`` entries with
    ``width``, ``height``, ``hfov_deg``), else the front frames' size and the defaults."""
    try:
        from pipelines.sim.config import CameraConfig
    except ImportError:
        return None
    rec = metadata.get("nav2goal.sensors", {})
    out = []
    for name in ("front", "down"):
        cfg: dict[str, Any] = {}
        raw = rec.get(name) or rec.get(f"{name}_json") or rec.get(f"camera_{name}")
        if isinstance(raw, str):
            try:
                raw = json.loads(raw)
            except ValueError:
                raw = None
        if isinstance(raw, dict):
            cfg = {k: raw[k] for k in ("width", "height", "hfov_deg") if k in raw}
        if name == "front" and not cfg:
            cfg = {"width": data.width, "height": data.height}
        out.append(CameraConfig(**cfg))
    return out[0], out[1]


def _world_of(metadata: dict[str, Any]) -> Any:
    if "nav2goal.world" not in metadata:
        return None
    try:
        from pipelines.sim.world import World
    except ImportError:
        return None
    return World.from_metadata(metadata)


class ReplayBackend:
    """Nearest logged frame in position and heading (see the module doc)."""

    def __init__(
        self,
        data: ReplayData,
        config: ReplayConfig | None = None,
        *,
        world: Any = None,
        cameras: tuple[Any, Any] | None = None,
        coral_stride: int = 8,
        control_hz: float = 6.0,
        max_substep_s: float = 0.01,
    ) -> None:
        if len(data.images) == 0:
            raise ReplayError("replay data holds no frames")
        self.data = data
        self.config = config or ReplayConfig()
        lam = self.config.yaw_weight_m_per_rad
        feats = np.column_stack([data.xy, lam * np.cos(data.yaw), lam * np.sin(data.yaw)])
        self._lam = lam
        self._tree = cKDTree(feats)
        lo, hi = data.xy.min(axis=0), data.xy.max(axis=0)
        pad = self.config.pos_tol_m + 10.0
        self.bounds = Bounds(lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)
        self.image_shape = (data.height, data.width, 3)
        c = self.config
        self.robot = RobotConfig(
            thrust_mps=c.thrust_mps,
            yaw_rate_per_class_deg=c.yaw_rate_per_class_deg,
            yaw_tau_s=c.yaw_tau_s,
        )
        self.still_water = Current(np.zeros(2), np.zeros(2), 1.0, 0.0)
        self.control_hz = float(control_hz)
        self.max_substep_s = float(max_substep_s)
        self.state: RobotState | None = None
        self.world = world
        self.cameras = cameras if cameras is not None else _cameras_of(data.metadata, data)
        self.coral_stride = coral_stride
        self._cache: dict[int, np.ndarray] = {}
        self._coral: dict[int, tuple[float, float]] = {}
        self.matches: list[int] = []

    def nearest(self, xy: np.ndarray, yaw: float, z: float | None = None) -> int | None:
        """Index of the nearest logged frame within the tolerances, or None (out of support).
        ``z`` (m, up) is matched only with ``z_tol_m`` set (and ignored when None)."""
        q = np.array([xy[0], xy[1], self._lam * math.cos(yaw), self._lam * math.sin(yaw)])
        z_tol = self.config.z_tol_m if z is not None else None
        zq = float(z) if z is not None else 0.0
        k = min(16 if z_tol is None else 64, len(self.data.images))
        _, idx = self._tree.query(q, k=k)
        tol_yaw = math.radians(self.config.yaw_tol_deg)
        for i in np.atleast_1d(idx):
            i = int(i)
            if i >= len(self.data.images):
                continue
            dp = float(np.hypot(*(self.data.xy[i] - xy)))
            dy = abs(float(wrap_angle(self.data.yaw[i] - yaw)))
            dz_ok = z_tol is None or abs(float(self.data.z[i]) - zq) <= z_tol
            if dp <= self.config.pos_tol_m and dy <= tol_yaw and dz_ok:
                return i
        return None

    def _image(self, i: int) -> np.ndarray:
        if i not in self._cache:
            img = cv2.imdecode(np.frombuffer(self.data.images[i], np.uint8), cv2.IMREAD_COLOR)
            if img is None:
                raise ReplayError(
                    f"log {self.data.log_ids[i]} frame {self.data.frame_idx[i]}: cannot decode"
                )
            self._cache[i] = img
        return self._cache[i]

    def _coral_of(self, i: int) -> tuple[float, float]:
        if (
            self.world is None
            or self.cameras is None
            or not np.isfinite(self.data.gt_position[i]).all()
        ):
            return float("nan"), float("nan")
        if i not in self._coral:
            R = rotation(float(self.data.gt_yaw[i]), float(self.data.gt_pitch[i]))
            p = self.data.gt_position[i]
            f = self.world.coral_fraction(p, R, "front", self.cameras[0], stride=self.coral_stride)
            d = self.world.coral_fraction(p, R, "down", self.cameras[1], stride=self.coral_stride)
            self._coral[i] = (float(f), float(d))
        return self._coral[i]

    def reset(self, mission: Mission, seed: int) -> RobotState:
        """The mission's start, at ``start_z`` or the depth of the nearest logged frame
        (``seed`` is unused: replayed motion is deterministic)."""
        x, y = mission.start_xy
        i = self.nearest(np.array([x, y]), mission.start_yaw)
        z = (
            mission.start_z
            if mission.start_z is not None
            else (float(self.data.z[i]) if i is not None else -2.0)
        )
        self.matches = []
        z = min(float(z), -self.robot.min_depth_m)
        self.state = RobotState(0.0, np.array([x, y, z], float), mission.start_yaw, 0.0, 0.0, 0.0)
        return self.state

    def step(self, yaw_class: int, pitch_class: int) -> StepOutcome:
        """One control period of the simulator's kinematics, in substeps of at most
        ``max_substep_s``; the depth is held below ``min_depth_m``."""
        if self.state is None:
            raise ReplayError("reset() the replay before step()")
        s = self.state
        dt = 1.0 / self.control_hz
        n = max(1, math.ceil(dt / self.max_substep_s - 1e-9))
        for _ in range(n):
            s = step_robot(s, dt / n, yaw_class, pitch_class, self.robot, self.still_water)
        if s.position[2] > -self.robot.min_depth_m:
            p = s.position.copy()
            p[2] = -self.robot.min_depth_m
            s = RobotState(s.t, p, s.yaw, s.pitch, s.yaw_rate, s.pitch_rate)
        self.state = s
        return StepOutcome(s)

    def observe(self, state: RobotState) -> Observation:
        i = self.nearest(state.position[:2], state.yaw, float(state.position[2]))
        if i is None:
            return Observation(None, float("nan"), float("nan"))
        self.matches.append(i)
        f, d = self._coral_of(i)
        return Observation(self._image(i), f, d)


class ReplayEnv(NavEnv):
    """``nav2goal/Replay-v0``: built from a lake's logged frames (``lake_root``, optional
    ``log_ids``) or from :class:`ReplayData`; a goal or waypoints with a start ``(x, y, yaw)``,
    or a :class:`Mission`."""

    def __init__(
        self,
        *,
        lake_root: str | Path | None = None,
        log_ids: list[str] | None = None,
        data: ReplayData | None = None,
        replay: ReplayConfig | None = None,
        mission: Mission | None = None,
        goal: tuple[float, float] | None = None,
        waypoints: Any = None,
        start: tuple[float, float, float] | None = None,
        config: EpisodeConfig | None = None,
        mission_config: MissionConfig | None = None,
        coral: bool = True,
        sim_config: Any = None,
        render_mode: str | None = None,
    ) -> None:
        rc = replay or ReplayConfig()
        cfg = config or EpisodeConfig()
        if data is None:
            if lake_root is None:
                raise ReplayError("Replay needs lake_root or data")
            data = read_replay_data(lake_root, log_ids, pose_source=rc.pose_source)
        world = _world_of(data.metadata) if coral else None
        cams = (sim_config.front, sim_config.down) if sim_config is not None else None
        backend = ReplayBackend(
            data, rc, world=world, cameras=cams, coral_stride=cfg.coral_stride,
            control_hz=cfg.control_hz,
        )  # fmt: skip
        super().__init__(
            backend, mission_from(mission, goal, waypoints, start), cfg, mission_config, render_mode
        )
