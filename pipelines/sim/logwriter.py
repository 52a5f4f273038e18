"""Swim a run and write it as one ROS 2 MCAP log (chunked, zstd, CDR, ros2msg schemas).

Every stamp comes from simulated time from a fixed epoch, so the same seed and arguments give
byte-identical files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from pipelines.policy import Policy, classes_from_probs
from pipelines.sim.camera import R_BC, intrinsics
from pipelines.sim.config import SimConfig
from pipelines.sim.env import GoalSequence, SimEnv
from pipelines.sim.errors import PolicyOutputError
from pipelines.sim.expert import Expert, avoid_classes, fence_yaw_class, follow_pitch_class
from pipelines.sim.messages import TOPICS, MessageFactory
from pipelines.sim.world import World

__all__ = ["RunSummary", "label_path", "log_name", "simulate_log", "swim"]

_KIND_TOPICS: dict[str, list[str]] = {}
for _topic, (_typ, _kind) in TOPICS.items():
    _KIND_TOPICS.setdefault(_kind, []).append(_topic)


@dataclass
class RunSummary:
    """What a run did: its log, its path (world x, y, z at the control rate) and events."""

    path: Path | None
    seed: int
    run_index: int
    preset: str
    seconds: float
    n_messages: int
    collisions: int
    trajectory: np.ndarray  # (n, 3) world metres at the control rate
    coral_under: float  # fraction of control steps with coral under the robot
    altitude_m: np.ndarray  # (n,) metres above the terrain
    goals_reached: int = 0
    previews: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    #: (n, 3) int64 rows (front-frame t_ns, yaw_class, pitch_class): the expert's label of
    #: every frame a policy saw (``swim(label=True)``); None without a labeller
    labels: np.ndarray | None = None


def log_name(preset: str, seed: int, run_index: int) -> str:
    return f"sim_{preset}_s{seed}_r{run_index:02d}.mcap"


def _metadata(env: SimEnv, policy_name: str) -> dict[str, dict[str, str]]:
    cfg = env.cfg
    rc = cfg.robot
    sensors = {
        name: {
            "width": c.width,
            "height": c.height,
            "fx_fy_cx_cy": list(intrinsics(c)),
            "hfov_deg": c.hfov_deg,
            "R_bc": R_BC[name].tolist(),
            "jpeg_quality": c.jpeg_quality,
        }
        for name, c in (("front", cfg.front), ("down", cfg.down))
    }
    return {
        "nav2goal.world": env.world.metadata(),
        "nav2goal.robot": {
            "thrust_mps": str(rc.thrust_mps),
            "yaw_rate_per_class_rad_s": repr(math.radians(rc.yaw_rate_per_class_deg)),
            "pitch_per_class_rad": repr(math.radians(rc.pitch_per_class_deg)),
            "robot_json": json.dumps(rc.model_dump(mode="json"), sort_keys=True),
            "rates_hz_json": json.dumps(
                {
                    k: getattr(cfg, f"{k}_hz")
                    for k in (
                        "control",
                        "down",
                        "imu",
                        "pressure",
                        "sonar",
                        "mag",
                        "gt",
                        "odom",
                        "camera_info",
                    )
                },
                sort_keys=True,
            ),
            "noise_json": json.dumps(cfg.noise.model_dump(mode="json"), sort_keys=True),
            "biases_json": json.dumps(env.sensors.biases(), sort_keys=True),
            "policy": policy_name,
        },
        "nav2goal.sensors": {
            "front_json": json.dumps(sensors["front"], sort_keys=True),
            "down_json": json.dumps(sensors["down"], sort_keys=True),
            "sonar_half_angle_deg": str(cfg.sonar_half_angle_deg),
            "sonar_max_range_m": str(cfg.sonar_max_range_m),
        },
    }


def swim(
    world: World,
    *,
    seed: int,
    seconds: float,
    run_index: int = 0,
    policy: Policy | None = None,
    goals: Sequence[tuple[float, float]] | np.ndarray | None = None,
    config: SimConfig | None = None,
    out: Path | None = None,
    n_previews: int = 0,
    label: bool = False,
) -> RunSummary:
    """Swim one run of ``seconds`` with the expert (``policy=None``) or ``policy``; write the
    MCAP to ``out`` when given. Returns a summary (and ``n_previews`` (front, down) frames).

    ``label`` (with a policy): the expert labels every front frame the policy saw with the
    action it would take in the true state there (the paper's labeller, who assigns a yaw and
    pitch to each image of earlier runs; its own generator, seeded by ``seed`` and
    ``run_index``); the log still records what was executed, the labels come back in
    :attr:`RunSummary.labels`."""
    cfg = config or SimConfig()
    env = SimEnv(world, cfg)
    obs = env.reset(seed, run_index)
    start_xy = obs.state.position[:2].copy()
    expert = Expert(world, cfg, env.rng_policy) if policy is None else None
    labeller = (
        Expert(world, cfg, np.random.default_rng([seed, run_index, 0x1ABE1]))
        if label and policy is not None
        else None
    )
    labels: list[tuple[int, int, int]] = []
    source = "expert" if policy is None else "policy"
    goal_seq = (
        GoalSequence(np.asarray(goals, dtype=np.float64).reshape(-1, 2), cfg.goal_reach_m)
        if goals is not None
        else None
    )
    n_steps = int(round(seconds * cfg.control_hz))
    preview_at = set(np.linspace(0, max(n_steps - 1, 0), n_previews).astype(int).tolist())
    fac = MessageFactory(
        cfg.front,
        cfg.down,
        cfg.sonar_half_angle_deg,
        cfg.sonar_max_range_m,
        {
            "gyro": (cfg.noise.gyro_noise_density**2) * cfg.imu_hz,
            "accel": (cfg.noise.accel_noise_density**2) * cfg.imu_hz,
            "mag": cfg.noise.mag_noise_t**2,
            "pressure": cfg.noise.pressure_noise_pa**2,
            "sonar": cfg.noise.sonar_noise_m**2,
        },
    )
    writer: Writer | None = None
    fh = None
    channels: dict[str, int] = {}
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        fh = open(out, "wb")  # noqa: SIM115 - closed in finally
        writer = Writer(fh, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="nav2goal-sim")
        schema_ids: dict[str, int] = {}
        for topic, (typ, _kind) in TOPICS.items():
            if typ not in schema_ids:
                schema_ids[typ] = writer.register_schema(typ, "ros2msg", fac.msgdef(typ).encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema_ids[typ])
    traj = np.zeros((n_steps, 3))
    alt = np.zeros(n_steps)
    coral_under = 0
    n_msgs = 0
    seq: dict[str, int] = {}
    previews: list[tuple[np.ndarray, np.ndarray]] = []
    policy_rng = env.rng_policy
    last_down: bytes | None = None
    try:
        for k in range(n_steps):
            s = obs.state
            traj[k] = s.position
            alt[k] = s.position[2] - float(world.height(s.position[0], s.position[1]))
            coral_under += int(bool(world.is_coral(s.position[0], s.position[1])))
            step_source = source
            if expert is not None:
                yc, pc = expert.act(s)
            else:
                goal = None
                if cfg.goal_pose == "onboard":  # what the robot believes: odom from its start
                    o_pos, _q = env.odom.pose()
                    xy = start_xy + o_pos[:2]
                    yaw = env.odom.yaw if env.odom.yaw is not None else s.yaw
                else:
                    xy, yaw = s.position[:2], s.yaw
                if goal_seq is not None and goal_seq.update(xy, obs.t_ns):
                    goal = goal_seq.body_goal(xy, yaw)
                assert obs.front is not None, "a policy needs the front camera (render_front)"
                yp, pp = policy.predict(obs.front, goal)  # type: ignore[union-attr]
                try:
                    yc, pc = classes_from_probs(yp, pp, policy_rng)
                except ValueError as exc:
                    raise PolicyOutputError(type(policy).__name__, str(exc)) from exc
                if cfg.fence_margin_m is not None:
                    back = fence_yaw_class(world, cfg, s, cfg.fence_margin_m)
                    if back is not None:
                        yc, step_source = back, "expert"
                if cfg.altitude_ceiling_m is not None and alt[k] > cfg.altitude_ceiling_m:
                    pc, step_source = follow_pitch_class(world, cfg, s), "expert"
                if cfg.obstacle_shield:
                    avoid = avoid_classes(world, cfg, s)
                    if avoid is not None:
                        (yc, pc), step_source = avoid, "expert"
                if labeller is not None:
                    labels.append((obs.t_ns, *labeller.act(s)))
            res = env.step(yc, pc, step_source)
            for ev in res.events:
                if ev.kind == "down":
                    last_down = ev.data["jpeg"]
                if writer is None:
                    continue
                for topic in _KIND_TOPICS[ev.kind]:
                    data = fac.encode(topic, ev.kind, ev.t_ns, ev.data)
                    i = seq.get(topic, 0)
                    seq[topic] = i + 1
                    writer.add_message(channels[topic], ev.t_ns, data, ev.t_ns, i)
                    n_msgs += 1
            if k in preview_at and obs.front_jpeg is not None and last_down is not None:
                import cv2

                f_img = cv2.imdecode(np.frombuffer(obs.front_jpeg, np.uint8), cv2.IMREAD_COLOR)
                d_img = cv2.imdecode(np.frombuffer(last_down, np.uint8), cv2.IMREAD_COLOR)
                assert f_img is not None and d_img is not None
                previews.append(
                    (
                        np.asarray(f_img),
                        np.asarray(d_img),
                    )
                )
            obs = res.obs
        if writer is not None:
            guards: dict[str, str] = {}  # what steered a policy's run besides the policy
            if policy is not None and cfg.fence_margin_m is not None:
                guards["fence_margin_m"] = repr(float(cfg.fence_margin_m))
            if policy is not None and cfg.altitude_ceiling_m is not None:
                guards["altitude_ceiling_m"] = repr(float(cfg.altitude_ceiling_m))
            if policy is not None and cfg.obstacle_shield:
                guards["obstacle_shield"] = "true"
            for name, rec in _metadata(env, source).items():
                writer.add_metadata(name, rec)
            writer.add_metadata(
                "nav2goal.run",
                {
                    "seed": str(seed),
                    "run_index": str(run_index),
                    "seconds": repr(float(seconds)),
                    "start_ns": str(env.t0_ns),
                    "source": source,
                    "collisions_json": json.dumps(
                        [[c.t_ns, c.kind, *c.position] for c in env.collisions]
                    ),
                    "goals_json": json.dumps(
                        [] if goal_seq is None else goal_seq.waypoints.tolist()
                    ),
                    "goals_reached_ns_json": json.dumps(
                        [] if goal_seq is None else goal_seq.reached_ns
                    ),
                    **guards,
                },
            )
            writer.finish()  # type: ignore[no-untyped-call]
    finally:
        if fh is not None:
            fh.close()
    return RunSummary(
        out,
        seed,
        run_index,
        world.params.preset,
        seconds,
        n_msgs,
        len(env.collisions),
        traj,
        coral_under / max(n_steps, 1),
        alt,
        0 if goal_seq is None else len(goal_seq.reached_ns),
        previews,
        np.asarray(labels, dtype=np.int64).reshape(-1, 3) if labeller is not None else None,
    )


def simulate_log(
    out_dir: str | Path,
    *,
    seed: int,
    minutes: float,
    preset: str = "calm",
    policy: Policy | None = None,
    goals: Sequence[tuple[float, float]] | np.ndarray | None = None,
    config: SimConfig | None = None,
    run_index: int = 0,
    world: World | None = None,
    label: bool = False,
) -> Path:
    """Write one run of ``minutes`` in the world of ``preset`` and ``seed`` to
    ``out_dir/sim_<preset>_s<seed>_r<run>.mcap`` and return its path; with ``label`` (and a
    policy) the expert's labels of its frames go to :func:`label_path` of it (Parquet:
    ``t_ns``, ``yaw_class``, ``pitch_class``; written whole, then renamed)."""
    if minutes <= 0:
        raise ValueError(f"minutes must be positive, got {minutes}")
    if label and policy is None:
        raise ValueError("label=True needs a policy: the expert's own runs are its labels")
    w = world if world is not None else World.from_preset(preset, seed)
    out = Path(out_dir) / log_name(w.params.preset, seed, run_index)
    run = swim(
        w,
        seed=seed,
        seconds=minutes * 60.0,
        run_index=run_index,
        policy=policy,
        goals=goals,
        config=config,
        out=out,
        label=label,
    )
    if run.labels is not None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        dest = label_path(out)
        tmp = dest.with_name(dest.name + ".tmp")
        cols = {"t_ns": pa.int64(), "yaw_class": pa.int8(), "pitch_class": pa.int8()}
        table = pa.table(
            {k: pa.array(run.labels[:, i], t) for i, (k, t) in enumerate(cols.items())}
        )
        pq.write_table(table, tmp)
        tmp.replace(dest)
    return out


def label_path(log: str | Path) -> Path:
    """Where :func:`simulate_log` puts the expert's labels of the log ``log`` (its name with
    ``.labels.parquet`` for ``.mcap``)."""
    p = Path(log)
    return p.with_name(p.stem + ".labels.parquet")
