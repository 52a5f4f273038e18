"""The paper's experiments, end to end, through every stage's public entry function.

Phase 1: the privileged expert swims (``pipelines.sim.simulate_log``); its logs are ingested,
smoothed, relabelled (a lake of their own) and a behaviour-cloning policy is trained.
Phase 2: the BC policy swims with uncertainty-guided exploration (the main lake) and, for
contrast, without (a lake of its own); both are ingested, smoothed and relabelled, and their
diversity and collisions compared. Phase 3: the goal-conditioned policy is trained on the
exploration data and evaluated in Reef against ``direct`` on the same random start/goal pairs
(paired), on spliced waypoint missions, and Replay is checked against Reef. Figures as PNG and
a JSON report go to ``out_dir``.
"""

from __future__ import annotations

import importlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipelines.closedloop.collect import CollectConfig, simulate_exploration_logs
from pipelines.closedloop.config import (
    ClosedLoopConfig,
    EpisodeConfig,
    ExplorationConfig,
    MissionConfig,
)
from pipelines.closedloop.diversity import summarise_diversity
from pipelines.closedloop.episode import run_episode
from pipelines.closedloop.errors import ClosedLoopError, ExperimentError
from pipelines.closedloop.evaluate import compare, make_env, make_policy, run_closed_loop
from pipelines.closedloop.lake_io import log_collisions, read_diversity_inputs, read_trajectories
from pipelines.closedloop.missions import splice_missions

__all__ = ["ExperimentConfig", "ExperimentSummary", "run_experiment"]


class ExperimentConfig(BaseModel):
    """Scale of the experiment; the defaults follow the paper (hours on 2 CPU cores)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, description="world seed and seed of every stage")
    world: str = "calm"
    camera_wh: tuple[int, int] = (160, 120)
    expert_logs: int = Field(10, ge=2)
    expert_minutes: float = Field(5.0, gt=0)
    explore_logs: int = Field(10, ge=2)
    explore_minutes: float = Field(5.0, gt=0)
    train_preset: str = "demo"
    tau: int = Field(30, ge=1)
    trials: int = Field(30, ge=1)
    mission_trials: int = Field(10, ge=1)
    n_waypoints: int = Field(10, ge=1)
    goal_range_m: tuple[float, float] = (15.0, 30.0)
    spacing_m: float = Field(6.0, gt=0)
    exploration: ExplorationConfig = ExplorationConfig()
    mc_samples: int | None = Field(None, ge=1)
    agreement_trials: int = Field(3, ge=0)
    episode: EpisodeConfig = EpisodeConfig()

    @classmethod
    def quick(cls, seed: int = 0) -> ExperimentConfig:
        """Toy scale: the whole experiment in minutes, for tests and smoke runs."""
        return cls(
            seed=seed, camera_wh=(96, 72), expert_logs=2, expert_minutes=0.4, explore_logs=2,
            explore_minutes=0.4, train_preset="tiny", tau=20, trials=3, mission_trials=1,
            n_waypoints=3, goal_range_m=(4.0, 7.0), spacing_m=3.0, mc_samples=4,
            agreement_trials=1, episode=EpisodeConfig(time_slack=1.5, time_margin_s=5.0),
        )  # fmt: skip


@dataclass
class ExperimentSummary:
    """Where everything went and the headline numbers."""

    lake: Path
    out_dir: Path
    runs: dict[str, str]
    aggregates: dict[str, dict[str, Any]]
    comparison: dict[str, dict[str, float]]
    diversity: dict[str, dict[str, float]]
    agreement: list[dict[str, Any]]
    report: Path
    plots: list[Path] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


def _stages() -> dict[str, Any]:
    """The stages' public entry functions (imported here: the experiment is an orchestrator)."""
    ingest = importlib.import_module("pipelines.ingest")
    odom = importlib.import_module("pipelines.odometry")
    relabel_flow = importlib.import_module("pipelines.relabel.flow")
    relabel_cfg = importlib.import_module("pipelines.relabel.config")
    train_run = importlib.import_module("pipelines.train.run")
    train_cfg = importlib.import_module("pipelines.train.config")
    sim = importlib.import_module("pipelines.sim")
    return {
        "ingest_log": ingest.ingest_log, "run_odometry": odom.run_odometry,
        "run_relabel": relabel_flow.run_relabel, "RelabelConfig": relabel_cfg.RelabelConfig,
        "run_train": train_run.run_train, "preset": train_cfg.preset, "sim": sim,
    }  # fmt: skip


def _call(stage: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Run another stage's entry function; its failure becomes one line naming the stage."""
    try:
        return fn(*args, **kwargs)
    except ClosedLoopError:
        raise
    except Exception as e:  # translate the foreign error at the boundary
        first = str(e).splitlines()[0] if str(e) else ""
        raise ExperimentError(f"{stage} failed: {type(e).__name__}: {first}") from e


def _process(st: dict[str, Any], logs: list[Path], lake: Path, cfg: ExperimentConfig) -> None:
    for p in logs:
        _call(f"ingest of {p}", st["ingest_log"], p, lake)
    _call(f"odometry on {lake}", st["run_odometry"], lake)
    rc = st["RelabelConfig"](tau=cfg.tau, seed=cfg.seed, split_by="log")
    _call(f"relabel of {lake}", st["run_relabel"], lake, config=rc)


def _diversity(lake: Path, horizon: int) -> dict[str, float]:
    d = summarise_diversity(**read_diversity_inputs(lake, horizon))
    col = log_collisions(lake)
    d["collisions"] = float(sum(col.values()))
    d["logs"] = float(len(col))
    return d


def run_experiment(
    lake_root: str | Path,
    *,
    out_dir: str | Path | None = None,
    config: ExperimentConfig,
    log: Callable[[str], Any] = lambda s: None,
) -> ExperimentSummary:
    """Run phases 1-3 (module doc); ``lake_root`` becomes the main (exploration) lake."""
    lake = Path(lake_root)
    out = Path(out_dir) if out_dir is not None else lake.parent / f"{lake.name}_experiment"
    out.mkdir(parents=True, exist_ok=True)
    lake.mkdir(parents=True, exist_ok=True)
    st = _stages()
    sim = st["sim"]
    cam = sim.CameraConfig(width=config.camera_wh[0], height=config.camera_wh[1])
    sim_cfg = sim.SimConfig(front=cam, down=cam)
    world = sim.World.from_preset(config.world, config.seed)
    secs: dict[str, float] = {}

    # ---- phase 1: expert logs, behaviour cloning
    t0 = time.perf_counter()
    lake_expert = out / "lake_expert"
    expert_logs = [
        _call("expert simulation", sim.simulate_log, out / "logs" / "expert", seed=config.seed,
              minutes=config.expert_minutes, config=sim_cfg, run_index=i, world=world)
        for i in range(config.expert_logs)
    ]  # fmt: skip
    _process(st, expert_logs, lake_expert, config)
    bc_cfg = st["preset"](config.train_preset, seed=config.seed, model={"kind": "bc"})
    bc = _call("bc training", st["run_train"], lake_expert, out_dir=out / "runs", config=bc_cfg)
    secs["phase1"] = time.perf_counter() - t0
    log(f"phase 1: {len(expert_logs)} expert logs, bc {bc.run_id} val yaw {bc.val_acc_yaw:.2f}")

    # ---- phase 2: BC with and without exploration
    t0 = time.perf_counter()
    collect = CollectConfig(
        seed=config.seed, minutes=config.explore_minutes, n_logs=config.explore_logs,
        first_run=100, world=config.world, exploration=config.exploration,
        mc_samples=config.mc_samples,
    )  # fmt: skip
    explore_logs = simulate_exploration_logs(
        out / "logs" / "explore", bc.run_dir, config=collect, sim_config=sim_cfg, world=world
    )
    plain = collect.model_copy(update={"explore": False})
    plain_logs = simulate_exploration_logs(
        out / "logs" / "bc_plain", bc.run_dir, config=plain, sim_config=sim_cfg, world=world
    )
    _process(st, explore_logs, lake, config)
    lake_plain = out / "lake_bc_plain"
    _process(st, plain_logs, lake_plain, config)
    diversity = {
        "exploration": _diversity(lake, config.tau),
        "bc_plain": _diversity(lake_plain, config.tau),
    }
    secs["phase2"] = time.perf_counter() - t0
    log(f"phase 2: diversity {json.dumps(diversity)}")

    # ---- phase 3: goal-conditioned policy, closed-loop evaluation
    t0 = time.perf_counter()
    gc_cfg = st["preset"](config.train_preset, seed=config.seed, model={"kind": "gc"},
                          data={"tau": config.tau})  # fmt: skip
    gc = _call("gc training", st["run_train"], lake, out_dir=out / "runs", config=gc_cfg)
    secs["train_gc"] = time.perf_counter() - t0
    ep = config.episode
    base = ClosedLoopConfig(
        trials=config.trials, seed=config.seed, env="reef", missions="goal", world=config.world,
        world_seed=config.seed, camera_wh=config.camera_wh, episode=ep,
        mission=MissionConfig(goal_range_m=config.goal_range_m), mc_samples=config.mc_samples,
    )  # fmt: skip
    t0 = time.perf_counter()
    res = {
        "gc": run_closed_loop(lake, policy="gc", run_dir=gc.run_dir, config=base,
                              json_path=out / "closed_loop_gc.json"),
        "direct": run_closed_loop(lake, policy="direct", config=base,
                                  json_path=out / "closed_loop_direct.json"),
    }  # fmt: skip
    comparison = compare(list(res["gc"].results), list(res["direct"].results), seed=config.seed)
    secs["eval_pairs"] = time.perf_counter() - t0
    # spliced waypoint missions along the exploration trajectories (sim world frame)
    t0 = time.perf_counter()
    mcfg = MissionConfig(n_waypoints=config.n_waypoints, spacing_m=config.spacing_m, margin_m=3.0)
    trajs = read_trajectories(lake, frame="ground_truth")
    env_reef = make_env(lake, base)
    missions = splice_missions(
        trajs, config.mission_trials, mcfg, config.seed, env_reef.backend.bounds
    )
    mission_cfg = base.model_copy(update={"missions": "spliced", "mission": mcfg,
                                          "trials": config.mission_trials})  # fmt: skip
    res["gc_missions"] = run_closed_loop(lake, policy="gc", run_dir=gc.run_dir, config=mission_cfg,
                                         missions=missions, json_path=out / "missions_gc.json")  # fmt: skip
    res["direct_missions"] = run_closed_loop(lake, policy="direct", config=mission_cfg,
                                             missions=missions, json_path=out / "missions_direct.json")  # fmt: skip
    secs["eval_missions"] = time.perf_counter() - t0
    # Replay vs Reef: same policy, same start, from logged poses of an exploration log
    t0 = time.perf_counter()
    agreement = _agreement(lake, gc.run_dir, base, trajs, config)
    secs["agreement"] = time.perf_counter() - t0

    from pipelines.closedloop import plots

    by = {"gc": list(res["gc"].results), "direct": list(res["direct"].results)}
    figs = [
        plots.plot_coral_cumulative(by, out / "coral_cumulative.png"),
        plots.plot_trajectories(world, by, out / "trajectories.png"),
        plots.plot_mission(world, trajs, missions[0], res["gc_missions"].results[0],
                           out / "mission.png"),
    ]  # fmt: skip
    aggregates = {f"{k} ({v.eval_id})": v.aggregate for k, v in res.items()}
    report = out / "report.json"
    doc = {
        "config": config.model_dump(mode="json"),
        "runs": {"bc": str(bc.run_dir), "gc": str(gc.run_dir)},
        "bc_val": {"yaw": bc.val_acc_yaw, "pitch": bc.val_acc_pitch},
        "gc_val": {"yaw": gc.val_acc_yaw, "pitch": gc.val_acc_pitch},
        "aggregates": aggregates, "comparison_gc_vs_direct": comparison,
        "diversity": diversity, "agreement": agreement, "seconds": secs,
        "eval_ids": {k: v.eval_id for k, v in res.items()},
    }  # fmt: skip
    report.write_text(json.dumps(doc, indent=1, sort_keys=True, default=float))
    return ExperimentSummary(
        lake, out, {"bc": str(bc.run_dir), "gc": str(gc.run_dir)}, aggregates, comparison,
        diversity, agreement, report, figs, secs,
    )  # fmt: skip


def _agreement(
    lake: Path, gc_run: Path, base: ClosedLoopConfig, trajs: list[Any], config: ExperimentConfig
) -> list[dict[str, Any]]:
    """gc from logged starts toward a logged pose ~10 s later, in Reef and in Replay (ground
    truth poses of the exploration logs): waypoints reached, end reasons, out-of-support."""
    if config.agreement_trials == 0:
        return []
    lo, hi = config.goal_range_m
    mc = MissionConfig(n_waypoints=1, spacing_m=min(4.0, lo), margin_m=3.0)
    reef = make_env(lake, base)
    try:
        ms = splice_missions(
            trajs, config.agreement_trials, mc, config.seed + 1, reef.backend.bounds
        )
    except Exception:  # noqa: BLE001 - too little logged path: report nothing rather than fail
        return []
    replay = make_env(lake, base.model_copy(update={"env": "replay", "replay": base.replay.model_copy(update={"pose_source": "ground_truth"})}))  # fmt: skip
    out = []
    for i, m in enumerate(ms):
        pol = make_policy("gc", gc_run, base)
        a = run_episode(reef, pol, m, seed=i)
        pol = make_policy("gc", gc_run, base)
        b = run_episode(replay, pol, m, seed=i)
        out.append({
            "mission": m.as_dict(), "reef_waypoints": a.waypoints_reached,
            "replay_waypoints": b.waypoints_reached, "reef_end": a.end_reason,
            "replay_end": b.end_reason, "replay_out_of_support": b.out_of_support,
            "agree": a.waypoints_reached == b.waypoints_reached,
            "in_support": b.out_of_support == 0,
            "final_gap_m": float(np.hypot(a.trace["x"][-1] - b.trace["x"][-1], a.trace["y"][-1] - b.trace["y"][-1])),
        })  # fmt: skip
    return out
