"""The step API: ``SimEnv.reset(seed)`` then ``SimEnv.step(yaw_class, pitch_class)`` once per
control period (1/6 s by default), returning the new observation and every sensor event of the
period, stamped in integer nanoseconds of simulated time (no wall clock anywhere)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from pipelines.sim.camera import PinholeCamera
from pipelines.sim.config import SimConfig
from pipelines.sim.render import encode_jpeg, render
from pipelines.sim.robot import Current, RobotState, quaternion_wxyz, step_robot
from pipelines.sim.sensors import OnboardOdometry, SensorSuite
from pipelines.sim.world import World

__all__ = ["Collision", "GoalSequence", "Observation", "SensorEvent", "SimEnv", "StepResult"]

EPOCH_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z


@dataclass(frozen=True)
class SensorEvent:
    """One sensor output: ``kind`` in imu, pressure, sonar, mag, ground_truth, odom, front,
    down, camera_info, action; ``t_ns`` absolute; ``data`` a small dict of numbers/bytes."""

    kind: str
    t_ns: int
    data: dict[str, Any]


@dataclass(frozen=True)
class Collision:
    t_ns: int
    position: tuple[float, float, float]
    kind: str  # 'terrain' or 'edge'


@dataclass(frozen=True)
class Observation:
    """What a policy sees at a control step: the decoded front JPEG (BGR uint8, as logged), the
    time, and (privileged, for evaluation and the expert) the true state."""

    t_ns: int
    front: np.ndarray | None
    front_jpeg: bytes | None
    state: RobotState


@dataclass(frozen=True)
class StepResult:
    obs: Observation
    events: list[SensorEvent]
    collided: bool


@dataclass
class GoalSequence:
    """Waypoints in world (x, y) metres; the active one is reached within ``reach_m``."""

    waypoints: np.ndarray
    reach_m: float = 2.0
    index: int = 0
    reached_ns: list[int] = field(default_factory=list)

    def update(self, xy: np.ndarray, t_ns: int) -> bool:
        """Advance past reached waypoints; True while a goal remains."""
        while self.index < len(self.waypoints) and (
            float(np.hypot(*(self.waypoints[self.index] - xy))) <= self.reach_m
        ):
            self.index += 1
            self.reached_ns.append(t_ns)
        return self.index < len(self.waypoints)

    def body_goal(self, xy: np.ndarray, yaw: float) -> np.ndarray | None:
        """The active goal in the planar body frame (gx forward, gy left), metres."""
        if self.index >= len(self.waypoints):
            return None
        d = self.waypoints[self.index] - xy
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


class _Schedule:
    """Sample times ``round(k * 1e9 / hz)`` ns after the start, for k = 0, 1, ..."""

    def __init__(self, hz: float) -> None:
        self.hz = hz
        self.k = 0

    def next_ns(self) -> int:
        return int(round(self.k * 1e9 / self.hz))


class SimEnv:
    """A run in ``world``: reset(seed, start) then step(yaw_class, pitch_class)."""

    STREAMS = ("imu", "ground_truth", "mag", "pressure", "sonar", "odom", "down", "camera_info")

    def __init__(self, world: World, config: SimConfig | None = None) -> None:
        self.world = world
        self.cfg = config or SimConfig()
        self.front_cam = PinholeCamera.make("front", self.cfg.front)
        self.down_cam = PinholeCamera.make("down", self.cfg.down)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        seed: int,
        run_index: int = 0,
        start: tuple[float, float, float, float] | None = None,
    ) -> Observation:
        """Start a run; ``start`` = (x, y, altitude above terrain, yaw) or drawn from the seed
        (over coral, away from the edges). Time starts at 2026-01-01 + seed days + run hours."""
        ss = np.random.SeedSequence([int(seed), int(run_index), 0xA0A])
        r_start, r_sens, r_cur, r_img, self.rng_policy = (
            np.random.default_rng(s) for s in ss.spawn(5)
        )
        self.t0_ns = (
            EPOCH_NS + (int(seed) % 50_000) * 86_400 * 10**9 + int(run_index) * 3600 * 10**9
        )
        self.current = Current.from_params(self.world.params, r_cur)
        self.sensors = SensorSuite(self.world, self.cfg, r_sens)
        self.rng_img = r_img
        w = self.world
        if start is None:
            ys, xs = np.nonzero(w.coral_mask)
            xy = np.stack([xs, ys], 1) * w.cell
            ok = w.inside(xy[:, 0], xy[:, 1], 20.0)
            xy = xy[ok] if ok.any() else np.array([[w.size / 2, w.size / 2]])
            x, y = xy[int(r_start.integers(0, len(xy)))]
            start = (float(x), float(y), 1.2, float(r_start.uniform(-math.pi, math.pi)))
        x, y, alt, yaw = start
        z = min(float(w.height(x, y)) + alt, -self.cfg.robot.min_depth_m)
        self.state = RobotState(0.0, np.array([x, y, z]), yaw, 0.0, 0.0, 0.0)
        self.odom = OnboardOdometry(self.cfg.robot.thrust_mps, self.sensors.hard_iron_estimate)
        self.sched = {k: _Schedule(getattr(self.cfg, f"{k}_hz")) for k in self._rates()}
        self.ctrl = _Schedule(self.cfg.control_hz)
        self.collisions: list[Collision] = []
        self._last_imu_ns: int | None = None
        self._obs = self._observe(0)
        return self._obs

    def _rates(self) -> list[str]:
        names = ["imu", "gt", "mag", "pressure", "sonar", "odom", "camera_info"]
        if self.cfg.render_down:
            names.append("down")
        return names

    @property
    def t_ns(self) -> int:
        return self.t0_ns + int(round(self.state.t * 1e9))

    # ------------------------------------------------------------------ stepping
    def _observe(self, rel_ns: int) -> Observation:
        jpeg = img = None
        if self.cfg.render_front:
            r = render(
                self.world,
                self.front_cam,
                self.state.position,
                self.state.R_wb,
                self.rng_img,
                self.cfg.noise.image_noise,
            )
            jpeg = encode_jpeg(r.image, self.cfg.front.jpeg_quality)
            img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        return Observation(self.t0_ns + rel_ns, img, jpeg, self.state)

    def step(self, yaw_class: int, pitch_class: int, source: str = "policy") -> StepResult:
        """Log the action and the current front frame, then advance one control period."""
        for name, c in (("yaw_class", yaw_class), ("pitch_class", pitch_class)):
            if not -3 <= int(c) <= 3:
                raise ValueError(f"{name}={c} is outside -3..3")
        yc, pc = int(yaw_class), int(pitch_class)
        t_start = self.ctrl.next_ns()
        self.ctrl.k += 1
        t_end = self.ctrl.next_ns()
        events: list[SensorEvent] = [
            SensorEvent("action", self.t0_ns + t_start, {"yaw": yc, "pitch": pc, "source": source})
        ]
        if self._obs.front_jpeg is not None:
            events.append(
                SensorEvent("front", self.t0_ns + t_start, {"jpeg": self._obs.front_jpeg})
            )
        n_coll = len(self.collisions)
        while True:
            name, t_ev = min(
                ((k, s.next_ns()) for k, s in self.sched.items()), key=lambda kv: kv[1]
            )
            if t_ev >= t_end:
                break
            self._advance_to(t_ev, yc, pc)
            self.sched[name].k += 1
            events.append(self._emit(name, t_ev))
        self._advance_to(t_end, yc, pc)
        self._obs = self._observe(t_end)
        return StepResult(self._obs, events, len(self.collisions) > n_coll)

    def _advance_to(self, rel_ns: int, yc: int, pc: int) -> None:
        t_target = rel_ns * 1e-9
        cfg = self.cfg
        while self.state.t < t_target - 1e-12:
            dt = min(cfg.max_substep_s, t_target - self.state.t)
            s = step_robot(self.state, dt, yc, pc, cfg.robot, self.current)
            s = self._resolve_contacts(s)
            self.state = s
        self.state = RobotState(
            t_target,
            self.state.position,
            self.state.yaw,
            self.state.pitch,
            self.state.yaw_rate,
            self.state.pitch_rate,
        )

    def _resolve_contacts(self, s: RobotState) -> RobotState:
        w = self.world
        rad = self.cfg.robot.radius_m
        p = s.position.copy()
        kind = None
        if not bool(w.inside(p[0], p[1], 1.0)):
            p[0] = float(np.clip(p[0], 1.0, w.size - 1.0))
            p[1] = float(np.clip(p[1], 1.0, w.size - 1.0))
            kind = "edge"
        if bool(w.collides(p, rad)):
            hmax = max(
                float(w.height(p[0] + dx, p[1] + dy))
                for dx, dy in ((0, 0), (rad, 0), (-rad, 0), (0, rad), (0, -rad))
            )
            p[2] = max(p[2], hmax + rad + 0.01)
            kind = kind or "terrain"
        p[2] = min(p[2], -self.cfg.robot.min_depth_m)
        if kind is not None:
            t_ns = self.t0_ns + int(round(s.t * 1e9))
            if not self.collisions or t_ns - self.collisions[-1].t_ns > 500_000_000:
                self.collisions.append(
                    Collision(t_ns, (float(p[0]), float(p[1]), float(p[2])), kind)
                )
            return RobotState(s.t, p, s.yaw, s.pitch, s.yaw_rate, s.pitch_rate)
        if p[2] != s.position[2]:
            return RobotState(s.t, p, s.yaw, s.pitch, s.yaw_rate, s.pitch_rate)
        return s

    def _emit(self, name: str, rel_ns: int) -> SensorEvent:
        s = self.state
        t_ns = self.t0_ns + rel_ns
        sen = self.sensors
        if name == "imu":
            dt = 1.0 / self.cfg.imu_hz
            acc = s.water_acceleration(self.cfg.robot.thrust_mps) + self.current.acceleration(s.t)
            gyro, f = sen.imu(s, acc, dt)
            self.odom.on_imu(gyro, f, dt)
            return SensorEvent("imu", t_ns, {"gyro": gyro, "accel": f})
        if name == "gt":
            return SensorEvent(
                "ground_truth",
                t_ns,
                {"position": s.position.copy(), "q": quaternion_wxyz(s.yaw, s.pitch)},
            )
        if name == "mag":
            m = sen.mag(s)
            self.odom.on_mag(m)
            return SensorEvent("mag", t_ns, {"field": m})
        if name == "pressure":
            pa = sen.pressure(s)
            from pipelines.sim.sensors import GRAVITY, RHO, SURFACE_PA

            self.odom.on_depth((pa - SURFACE_PA) / (RHO * GRAVITY))
            return SensorEvent("pressure", t_ns, {"pa": pa})
        if name == "sonar":
            return SensorEvent("sonar", t_ns, {"range": sen.sonar(s)})
        if name == "odom":
            pos, q = self.odom.pose()
            return SensorEvent(
                "odom", t_ns, {"position": pos, "q": q, "speed": self.cfg.robot.thrust_mps}
            )
        if name == "camera_info":
            return SensorEvent("camera_info", t_ns, {})
        if name == "down":
            r = render(
                self.world,
                self.down_cam,
                s.position,
                s.R_wb,
                self.rng_img,
                self.cfg.noise.image_noise,
            )
            return SensorEvent(
                "down", t_ns, {"jpeg": encode_jpeg(r.image, self.cfg.down.jpeg_quality)}
            )
        raise KeyError(name)
