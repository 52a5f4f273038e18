"""Closed-loop evaluation: drive a policy through missions, one record per episode, the
aggregate with intervals, and paired comparisons of two policies on the same missions.

``run_closed_loop`` is the entry function (a Prefect flow can call it): it reads the lake,
writes the ``closed_loop`` partition ``eval_id`` and a JSON document of every episode
(``_meta/closed_loop/<eval_id>.json``), and returns a :class:`ClosedLoopSummary`.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.closedloop.config import ClosedLoopConfig, MissionConfig, config_hash
from pipelines.closedloop.env import NavEnv
from pipelines.closedloop.episode import EpisodeResult, run_episode
from pipelines.closedloop.errors import ConfigError, MissionError
from pipelines.closedloop.lake_io import (
    log_metadata,
    read_replay_data,
    read_trajectories,
    write_closed_loop,
)
from pipelines.closedloop.missions import (
    Bounds,
    Mission,
    random_goal_missions,
    random_missions,
    splice_missions,
)
from pipelines.closedloop.policies import (
    BehaviourPriorPolicy,
    DirectPolicy,
    EnsemblePolicy,
    GoalClipPolicy,
    GoalFreePolicy,
    load_trained_policy,
)
from pipelines.policy import Policy
from storage import Lake

__all__ = [
    "ClosedLoopSummary",
    "aggregate",
    "build_missions",
    "compare",
    "episode_seed",
    "evaluate",
    "make_env",
    "make_policy",
    "run_closed_loop",
    "run_dirs",
]

#: one training run directory, or several whose policies are averaged (an ensemble)
RunDirs = str | Path | Sequence[str | Path] | None


def run_dirs(run_dir: RunDirs) -> list[Path]:
    """The run directories of ``run_dir`` (one path or a sequence of them; None: none)."""
    if run_dir is None:
        return []
    if isinstance(run_dir, str | Path):
        return [Path(run_dir)]
    return [Path(r) for r in run_dir]


def episode_seed(seed: int, i: int) -> int:
    """The seed of episode ``i`` of an evaluation seeded ``seed`` (independent streams)."""
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


def make_policy(name: str, run_dir: RunDirs, config: ClosedLoopConfig) -> Policy:
    """``direct``, or a trained ``bc``/``gc`` run (``bc`` never sees the goal); several runs
    make an :class:`EnsemblePolicy` of their distributions."""
    if name not in ("direct", "bc", "gc"):
        raise ConfigError(f"policy must be direct, bc or gc, got {name!r}")
    if config.behaviour_run is not None and name != "gc":
        raise ConfigError(f"a behaviour prior multiplies a gc's distributions, not {name!r}'s")
    if name == "direct":
        return DirectPolicy(config.direct)
    dirs = run_dirs(run_dir)
    if not dirs:
        raise ConfigError(f"policy {name!r} needs --run RUN_DIR")
    opts: dict[str, Any] = {"seed": config.seed}
    if config.mc_samples is not None:
        opts["n_samples"] = config.mc_samples
    members = [load_trained_policy(d, **opts) for d in dirs]
    p = members[0] if len(members) == 1 else EnsemblePolicy(members)
    if name == "bc":
        return GoalFreePolicy(p)
    if config.goal_clip_m is not None or config.goal_floor_m is not None:
        p = GoalClipPolicy(p, config.goal_clip_m, config.goal_floor_m)
    if config.behaviour_run is None:
        return p
    bc = load_trained_policy(config.behaviour_run, **opts)
    return BehaviourPriorPolicy(p, bc, config.behaviour_weight, config.behaviour_heads)


def _world_seed(lake: Lake, config: ClosedLoopConfig) -> tuple[str, int]:
    if config.world_seed is not None:
        return config.world, config.world_seed
    for log_id in lake.keys("logs"):
        rec = log_metadata(lake, log_id).get("nav2goal.world")
        if rec and "seed" in rec:
            return str(rec.get("preset", config.world)), int(rec["seed"])
    return config.world, 0


def make_env(
    lake_root: str | Path, config: ClosedLoopConfig, *, render_images: bool = True
) -> NavEnv:
    """The configured environment: ``reef`` (the lake's simulated world, or the configured
    preset and seed) or ``replay`` (the lake's logged frames)."""
    if config.env == "reef":
        from pipelines.closedloop.reef import ReefEnv
        from pipelines.sim.config import CameraConfig, SimConfig

        preset, wseed = _world_seed(Lake(lake_root), config)
        w, h = config.camera_wh
        cam = CameraConfig(width=w, height=h)
        return ReefEnv(
            preset=preset,
            world_seed=wseed,
            sim_config=SimConfig(front=cam, down=cam),
            config=config.episode,
            mission_config=config.mission,
            render_images=render_images,
        )
    from pipelines.closedloop.replay import ReplayEnv

    data = read_replay_data(lake_root, pose_source=config.replay.pose_source)
    return ReplayEnv(data=data, replay=config.replay, config=config.episode)


def build_missions(
    lake_root: str | Path, config: ClosedLoopConfig, bounds: Bounds
) -> list[Mission]:
    """``trials`` missions: random start/goal pairs, spliced waypoint missions or random
    waypoint missions (Reef); in Replay every mission is cut from the logged trajectories so
    it starts in the support (a goal mission is a one-waypoint splice)."""
    mc, n, seed = config.mission, config.trials, config.seed
    if config.env == "reef" and config.missions == "goal":
        return random_goal_missions(n, bounds, mc, seed)
    if config.missions == "random":
        return random_missions(n, bounds, mc, seed)
    lake = Lake(lake_root)
    frame = "samples"
    if config.env == "reef" or config.replay.pose_source == "ground_truth":
        frame = "ground_truth" if lake.keys("ground_truth") else "samples"
    trajs = read_trajectories(lake_root, frame=frame, collision_cut_s=mc.collision_cut_s)
    if config.missions == "goal":
        lo, hi = mc.goal_range_m
        mc = MissionConfig.model_validate(
            {**mc.model_dump(), "n_waypoints": 1, "spacing_m": (lo + hi) / 2}
        )
    out = splice_missions(trajs, n, mc, seed, bounds if config.env == "reef" else None)
    if config.missions == "goal":
        out = [
            Mission(
                f"pair-{i:03d}", "pair", m.start_xy, m.start_yaw, m.waypoints, m.start_z, m.sources
            )
            for i, m in enumerate(out)
        ]
    return out


def evaluate(
    env: NavEnv, policy: Policy, missions: list[Mission], *, seed: int, action: str = "mean"
) -> list[EpisodeResult]:
    """Every mission once, episode ``i`` seeded :func:`episode_seed` (seed, i)."""
    return [
        run_episode(env, policy, m, seed=episode_seed(seed, i), action=action)
        for i, m in enumerate(missions)
    ]


def aggregate(results: list[EpisodeResult], *, seed: int) -> dict[str, Any]:
    """Rates with Wilson intervals, means with seeded bootstrap intervals (as dicts)."""
    from pipelines.closedloop.stats import bootstrap_mean, wilson

    n = len(results)
    arr = {k: np.array([getattr(r, k) for r in results], dtype=np.float64)
           for k in ("time_s", "path_m", "coral_visible", "waypoints_reached", "n_waypoints")}  # fmt: skip
    return {
        "n": n,
        "reached": wilson(sum(r.reached for r in results), n).as_dict(),
        "collisions": wilson(sum(r.collisions > 0 for r in results), n).as_dict(),
        "waypoints_reached": bootstrap_mean(arr["waypoints_reached"], seed=seed).as_dict(),
        "waypoint_fraction": bootstrap_mean(arr["waypoints_reached"] / arr["n_waypoints"], seed=seed).as_dict(),
        "time_s": bootstrap_mean(arr["time_s"], seed=seed).as_dict(),
        "path_m": bootstrap_mean(arr["path_m"], seed=seed).as_dict(),
        "coral_visible": bootstrap_mean(arr["coral_visible"], seed=seed).as_dict(),
        "out_of_support": int(sum(r.out_of_support for r in results)),
        "end_reasons": {k: sum(r.end_reason == k for r in results) for k in sorted({r.end_reason for r in results})},
    }  # fmt: skip


def compare(a: list[EpisodeResult], b: list[EpisodeResult], *, seed: int) -> dict[str, Any]:
    """Paired comparison of two policies on the same missions and seeds (a vs b)."""
    from pipelines.closedloop.stats import paired_difference, paired_ratio

    if [r.mission.name for r in a] != [r.mission.name for r in b]:
        raise MissionError("paired comparison needs the same missions in the same order")
    if [r.seed for r in a] != [r.seed for r in b]:
        raise MissionError("paired comparison needs the same episode seeds")

    def col(rs: list[EpisodeResult], k: str) -> np.ndarray:
        return np.array([float(getattr(r, k)) for r in rs])

    return {
        "coral_ratio": paired_ratio(col(a, "coral_visible"), col(b, "coral_visible"), seed=seed).as_dict(),
        "coral_diff": paired_difference(col(a, "coral_visible"), col(b, "coral_visible"), seed=seed).as_dict(),
        "reached_diff": paired_difference(col(a, "reached"), col(b, "reached"), seed=seed).as_dict(),
        "time_diff_s": paired_difference(col(a, "time_s"), col(b, "time_s"), seed=seed).as_dict(),
        "path_diff_m": paired_difference(col(a, "path_m"), col(b, "path_m"), seed=seed).as_dict(),
    }  # fmt: skip


@dataclass(frozen=True)
class ClosedLoopSummary:
    """What one closed-loop evaluation wrote, with its aggregate."""

    eval_id: str
    policy: str
    run_id: str
    env: str
    missions: str
    n_episodes: int
    aggregate: dict[str, Any]
    json_meta: str
    seconds: float
    results: tuple[EpisodeResult, ...] = ()


def _eval_id(policy: str, run_id: str, config: ClosedLoopConfig) -> str:
    h = hashlib.sha256(f"{policy}|{run_id}|{config_hash(config)}".encode()).hexdigest()
    return h[:16]


def rows_of(
    results: list[EpisodeResult], policy: str, run_id: str, env: str, seed: int
) -> list[dict[str, Any]]:
    """``closed_loop`` rows (without ``eval_id``) of an evaluation's episodes."""
    rows = []
    for i, r in enumerate(results):
        s = r.summary()
        s["mission"] = r.mission.kind
        rows.append({**s, "episode": i, "policy": policy, "run_id": run_id, "env": env})
    return rows


def run_closed_loop(
    lake_root: str | Path,
    *,
    policy: str,
    run_dir: RunDirs = None,
    config: ClosedLoopConfig,
    missions: list[Mission] | None = None,
    json_path: str | Path | None = None,
) -> ClosedLoopSummary:
    """Evaluate ``policy`` over ``config.trials`` missions (built from the seed unless given),
    write the ``closed_loop`` rows and the JSON of every episode; same config, same numbers.
    Several ``run_dir`` are one ensemble policy, its ``run_id`` their names joined by '+'."""
    t0 = time.perf_counter()
    pol = make_policy(policy, run_dir, config)
    env = make_env(lake_root, config, render_images=policy != "direct")
    ms = missions if missions is not None else build_missions(lake_root, config, env.backend.bounds)
    results = evaluate(env, pol, ms, seed=config.seed, action=config.episode.action)
    run_id = "+".join(d.name for d in run_dirs(run_dir))
    eval_id = _eval_id(policy, run_id, config)
    agg = aggregate(results, seed=config.seed)
    rows = rows_of(results, policy, run_id, config.env, config.seed)
    write_closed_loop(lake_root, eval_id, rows)
    doc = {
        "eval_id": eval_id, "policy": policy, "run_id": run_id, "env": config.env,
        "config": config.model_dump(mode="json"), "aggregate": agg,
        "episodes": [r.as_dict() for r in results],
    }  # fmt: skip
    name = f"closed_loop/{eval_id}"
    Lake(lake_root).write_meta(name, doc)
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(doc, indent=1, sort_keys=True, default=float))
    return ClosedLoopSummary(
        eval_id, policy, run_id, config.env, config.missions, len(results), agg, name,
        time.perf_counter() - t0, tuple(results),
    )  # fmt: skip
