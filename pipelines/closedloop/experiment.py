"""The paper's experiments, end to end, through every stage's public entry function.

Phase 1: the privileged expert swims (``pipelines.sim.simulate_log``); its logs are ingested,
smoothed, relabelled (a lake of their own) and a behaviour-cloning policy is trained; with
``label_logs``, that policy swims, the expert labels every frame it saw, and bc is trained again
on the expert's logs and the labelled ones (``OUT/lake_bc``; the paper's labeller).
Phase 2: the BC policy swims with uncertainty-guided exploration (the main lake) and, for
contrast, without (a lake of its own); both are ingested, smoothed and relabelled, and their
diversity and collisions compared. Phase 3: the goal-conditioned policy is trained on the
exploration data (with ``gc_with_expert``, on phase 1's expert logs too, in a lake of their
own) and evaluated in Reef against ``direct`` on the same random start/goal pairs
(paired), on spliced waypoint missions, and Replay is checked against Reef. Figures as PNG and
a JSON report go to ``out_dir``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import polars as pl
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
from pipelines.closedloop.errors import ClosedLoopError, ConfigError, ExperimentError
from pipelines.closedloop.evaluate import compare, make_env, make_policy, run_closed_loop
from pipelines.closedloop.lake_io import log_collisions, read_diversity_inputs, read_trajectories
from pipelines.closedloop.missions import splice_missions, wrap_angle
from pipelines.closedloop.replay import ReplayBackend
from pipelines.closedloop.stats import rate_ratio
from pipelines.configs import deep_merge, validate
from pipelines.version import code_version, environment
from storage import Lake

__all__ = ["SCALES", "ExperimentConfig", "ExperimentSummary", "run_experiment"]

#: fields that only change the evaluation: a cached phase (data, training) survives them
_EVAL_FIELDS = frozenset(
    {"trials", "mission_trials", "n_waypoints", "goal_range_m", "spacing_m",
     "agreement_trials", "episode", "gc_goal_clip_m", "gc_tau", "gc_train_overrides",
     "collision_cut_s", "gc_members", "gc_with_expert", "eval_mc_samples",
     "gc_goal_floor_m", "gc_from_bc"}
)  # fmt: skip
#: the code (stage packages, files) that makes the phases' data and policies
_PHASE_CODE = ("sim", "ingest", "odometry", "relabel", "train", "policy.py",
               "closedloop/collect.py", "closedloop/exploration.py")  # fmt: skip
#: the fields and code phase 1 (expert logs, bc) depends on: a change of phase 2 alone (its
#: logs, exploration, fence) keeps the bc
_PHASE1_FIELDS = frozenset(
    {"seed", "world", "camera_wh", "expert_logs", "expert_minutes", "train_preset",
     "train_overrides", "tau"}
)  # fmt: skip
_PHASE1_CODE = ("sim", "ingest", "odometry", "relabel", "train", "policy.py")
#: phase 1's second round (labelled runs of the first bc) adds these fields and this code
_LABEL_FIELDS = frozenset(
    {"label_logs", "label_minutes", "label_fence_m", "label_ceiling_m", "label_action"}
)
_LABEL_CODE = ("closedloop/collect.py",)


def _key(fields: dict[str, Any], code: tuple[str, ...]) -> str:
    """16 hex digits of the SHA-256 of ``fields`` and the versions of the ``code`` stages."""
    d = {**fields, "code": {c: code_version(c) for c in code}}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


class ExperimentConfig(BaseModel):
    """Scale of the experiment; the defaults follow the paper (hours on 2 CPU cores)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, description="world seed and seed of every stage")
    world: str = "calm"
    camera_wh: tuple[int, int] = (160, 120)
    expert_logs: int = Field(10, ge=2)
    expert_minutes: float = Field(5.0, gt=0)
    #: phase 1's second round: the first bc swims this many runs of ``label_minutes``, the
    #: expert labels every frame it saw (the paper's labeller, who labels the images of
    #: earlier runs of the vehicle; DAgger), and bc is trained again on the expert's logs and
    #: these; 0: one round, bc from the expert's own runs alone
    label_logs: int = Field(0, ge=0)
    label_minutes: float = Field(5.0, gt=0)
    #: the labelled runs turn back closer than this to the world's edge (m); None: no fence
    label_fence_m: float | None = Field(None, gt=0.0)
    #: the labelled runs dive back, by the expert's terrain following, where they are higher
    #: than this above the reef (m; ``CollectConfig.altitude_ceiling_m``), so the expert labels
    #: the first bc near the reef; None: no ceiling
    label_ceiling_m: float | None = Field(None, gt=0.0)
    #: how the first bc's distributions become its classes in the labelled runs
    #: (``CollectConfig.action``): 'mean', as the closed-loop episodes drive it, so the expert
    #: labels the states the deployed policy meets; 'sample', a seeded draw
    label_action: Literal["sample", "mean"] = "mean"
    explore_logs: int = Field(10, ge=2)
    explore_minutes: float = Field(5.0, gt=0)
    plain_logs: int | None = Field(None, ge=1, description="BC logs without exploration")
    #: phase 2's runs (exploration and plain bc) turn back closer than this to the world's
    #: edge (m; the expert's rule, ``CollectConfig.fence_margin_m``); None: no fence, the paper
    explore_fence_m: float | None = Field(None, gt=0.0)
    #: phase 2's runs turn away from terrain too steep to climb in time (the expert's
    #: avoidance, ``CollectConfig.obstacle_shield``); False: none, the paper
    explore_shield: bool = False
    #: phase 2's runs dive back, by the expert's terrain following, where they are higher than
    #: this above the reef (m; ``CollectConfig.altitude_ceiling_m``); None: no ceiling, the paper
    explore_ceiling_m: float | None = Field(None, gt=0.0)
    #: how bc's distributions become classes in phase 2's runs (``CollectConfig.action``):
    #: 'sample', a seeded draw, or 'mean', the rounded expected class the episodes drive with
    explore_action: Literal["sample", "mean"] = "sample"
    #: the expert labels the pitch of every frame of the exploration runs (their yaw stays the
    #: executed one, which the hindsight goals explain), and the gc learns that pitch; False:
    #: the executed pitch, the paper
    explore_label_pitch: bool = False
    train_preset: str = "demo"
    #: nested overrides of the training preset, e.g. {"data": {"image_height": 48}}
    train_overrides: dict[str, Any] = Field(default_factory=dict)
    tau: int = Field(30, ge=1, description="relabel: max goal offset, control steps")
    #: gc training's max goal offset (steps) for its per-epoch hindsight goals; None: tau
    gc_tau: int | None = Field(None, ge=1)
    #: overrides of the gc training only (after ``train_overrides``)
    gc_train_overrides: dict[str, Any] = Field(default_factory=dict)
    #: gc trainings, seeded ``seed + 100 i``, whose distributions the evaluated gc averages
    #: (``EnsemblePolicy``); 1: one network
    gc_members: int = Field(1, ge=1)
    #: gc learns from phase 1's expert logs as well as phase 2's (hindsight goals on both;
    #: ``OUT/lake_gc``, the exploration lake itself unchanged); False: phase 2 alone, the paper
    gc_with_expert: bool = False
    #: the gc's weights start from phase 1's bc (``TrainConfig.init``; the paper's bc
    #: "extended" with the goal): 'full' trains everything from there, 'frozen' holds the
    #: bc's backbone; 'none': fresh weights (measured 2026-12-24 on seeds 5 and 6, not kept)
    gc_from_bc: Literal["none", "full", "frozen"] = "none"
    trials: int = Field(30, ge=1)
    mission_trials: int = Field(10, ge=1)
    n_waypoints: int = Field(10, ge=1)
    goal_range_m: tuple[float, float] = (15.0, 30.0)
    spacing_m: float = Field(6.0, gt=0)
    exploration: ExplorationConfig = ExplorationConfig()
    mc_samples: int | None = Field(None, ge=1)
    #: MC dropout samples a trained policy averages per step in the closed-loop evaluation
    #: (None: ``mc_samples``; phase 2's runs keep ``mc_samples``)
    eval_mc_samples: int | None = Field(None, ge=1)
    agreement_trials: int = Field(3, ge=0)
    episode: EpisodeConfig = EpisodeConfig()
    #: also evaluate gc shown goals clipped to this range (m; None: only the raw goal)
    gc_goal_clip_m: float | None = Field(None, gt=0)
    #: gc (raw and clipped) is shown a goal nearer than this at this range, its direction
    #: kept (m; ``ClosedLoopConfig.goal_floor_m``; None: as it is); gc_clip's floor is at
    #: most its clip, so with a floor past the clip gc_clip sees every goal at the clip
    gc_goal_floor_m: float | None = Field(None, gt=0)
    #: spliced missions leave out the logged stretches this many seconds before and after
    #: each logged collision (MissionConfig.collision_cut_s)
    collision_cut_s: tuple[float, float] = (0.0, 0.0)
    #: phase 2's lakes (the gc's training data) are relabelled leaving out the samples this
    #: many seconds before and after each logged terrain collision (JoinConfig.collision_cut_s)
    phase2_collision_cut_s: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def quick(cls, seed: int = 0) -> ExperimentConfig:
        """Toy scale: the whole experiment in minutes, for tests and smoke runs."""
        return cls(
            seed=seed, camera_wh=(96, 72), expert_logs=2, expert_minutes=0.4, explore_logs=2,
            explore_minutes=0.4, train_preset="tiny", tau=20, trials=3, mission_trials=1,
            n_waypoints=3, goal_range_m=(4.0, 7.0), spacing_m=3.0, mc_samples=4,
            agreement_trials=1, episode=EpisodeConfig(time_slack=1.5, time_margin_s=5.0),
        )  # fmt: skip

    @classmethod
    def medium(cls, seed: int = 0) -> ExperimentConfig:
        """About 30 minutes on a shared 2-core machine: 16 simulated minutes of expert logs,
        16 of exploration (8 of plain BC for contrast), a small ResNet (width 16) on 48x64
        images for 8 epochs, gc trained on hindsight goals up to 90 steps (15 s) ahead from
        every sample (``quality_ok`` flags an absolute pose sigma over 1 m, most of a 4-minute
        log, while a goal needs only the pose relative to 15 s earlier), the
        paper's 30 start/goal pairs (15-30 m) and 6 spliced 10-waypoint missions; gc is
        evaluated on the raw goal and on the goal clipped to 4 m. Phase 2's runs turn back 12 m
        from the world's edge (the expert's margin; ``explore_fence_m``): without it the
        exploring bc slid along the edge (1.5-3 contacts a minute) and gc learnt from it
        (large scale, seeds 2 and 3, two trainings each: gc_clip reached 23, 24 and 29, 30 of
        30 with 7, 5 and 1, 0 collisions, against 18 / 10 and 26 / 2 without; docs/experiment.md)."""
        net = {"threads": 1, "model": {"width": 16, "hidden": 64},
               "data": {"image_height": 48, "image_width": 64},
               "optim": {"epochs": 8, "batch_size": 32}, "eval": {"mc_samples": 8}}  # fmt: skip
        return cls(
            seed=seed, camera_wh=(96, 72), expert_logs=4, expert_minutes=4.0, explore_logs=4,
            explore_minutes=4.0, plain_logs=2, train_preset="demo", train_overrides=net,
            trials=30, mission_trials=6, n_waypoints=10, goal_range_m=(15.0, 30.0),
            spacing_m=6.0, mc_samples=8, agreement_trials=3,
            episode=EpisodeConfig(time_slack=2.0, time_margin_s=20.0), gc_tau=90,
            gc_train_overrides={"data": {"require_quality_ok": False}}, gc_goal_clip_m=4.0,
            explore_fence_m=12.0,
        )  # fmt: skip

    @classmethod
    def large(cls, seed: int = 0) -> ExperimentConfig:
        """:meth:`medium` with the paper's amount of data: 60 simulated minutes of expert logs
        (21,600 samples at 6 Hz) and 60 of exploration, 15 epochs (40 minutes on 2 shared cores)."""
        m = cls.medium(seed)
        over = deep_merge(dict(m.train_overrides), {"optim": {"epochs": 15}})
        # the goal clip chosen on other pairs (seed 1: 3 m reached 30/30, coral 1.32x direct;
        # 2 m 27/30, 1.37x; 4 m evaluated only on the reported pairs) than those reported.
        # The collision cut chosen on seed 1's six missions (2026-12-16): gc_clip 9.0 -> 9.5
        # waypoints of 10 (without it one mission ended in a collision at waypoint 4; with it
        # one left the world at waypoint 7), direct 10.0 with the cut; climb_tail 0.3 gave 10.0
        # but 35 % less coral (134 vs 205 per mission, below direct's 158), so it stays off.
        # 12 missions (2026-12-17): with 6, the mean's interval spanned 3 waypoints.
        # gc trained on mirrored images too (augment.hflip), chosen on seed 2's 30 pairs
        # (gc_clip collisions 3 -> 1), held on seed 0 (1 -> 1) but not on seed 3 (1 -> 4,
        # reached 28 -> 24): not kept (docs/experiment.md)
        # gc_members 3 (an ensemble of three trainings) measured on seeds 0, 2, 3: more
        # collisions than the one network on seed 2 (5 of 30 against 3) and less coral on
        # seeds 0 and 3 (1.07x against 1.32x, 1.10x against 1.14x), at three times the cost:
        # one network.
        # Phase 1's labelled round (label_logs 8 x 5 min, 2026-12-18, seed 0): the bc climbs
        # where the expert does, but gc_clip reached 24 / 27 of 30 with 6 / 2 collisions (phase
        # 2 sampled / driven by the rounded mean) against 29 / 1 without; the mean-driven one's
        # gc reached 8.92 of 10 on the other build's missions (6.50 without), but on seed 2 the
        # same recipe was worse everywhere (gc 26 / 4 against 29 / 1, missions 8.67 vs 9.42): off
        # gc_tau 105 with the goal floor of 4 m (2026-12-24; docs/experiment.md): without the
        # floor a gc of goals farther than 90 steps circles a goal abeam within its turning
        # circle; with it seeds 3 / 4 gave 27 / 1, 1.28x, 9.50 and 30 / 0, 1.13x, 9.25 against
        # 28 / 1, 1.22x, 9.42 and 27 / 3, 1.05x, 8.75 at 90 steps without (chosen there); on
        # seeds 5 / 6, held out, 28 / 2, 1.04x, 9.08 and 25 / 5, 0.97x, 7.83 against 29 / 1,
        # 1.03x, 9.50 and 21 / 9, 0.84x, 7.92.
        return m.model_copy(update={
            "expert_logs": 12, "expert_minutes": 5.0, "explore_logs": 12,
            "explore_minutes": 5.0, "plain_logs": 2, "train_overrides": over,
            "gc_goal_clip_m": 3.0, "collision_cut_s": (6.0, 2.0), "agreement_trials": 24,
            "mission_trials": 12, "gc_tau": 105, "gc_goal_floor_m": 4.0,
        })  # fmt: skip

    @classmethod
    def scale(cls, name: str, seed: int = 0) -> ExperimentConfig:
        """The preset of :data:`SCALES` called ``name``."""
        if name not in SCALES:
            raise ConfigError(f"field 'scale': unknown scale {name!r}; one of {', '.join(SCALES)}")
        return SCALES[name](seed)

    def with_overrides(self, items: list[str]) -> ExperimentConfig:
        """This config with ``FIELD=VALUE`` items applied, ``VALUE`` read as JSON (a bare word
        is a string; a table merges into the field's table, ``episode={"action": "argmax"}``),
        e.g. ``["gc_tau=120", "gc_goal_clip_m=null"]``. An unknown field or a value the field
        does not take raises :class:`ConfigError` naming the field."""
        over: dict[str, Any] = {}
        for item in items:
            name, sep, text = item.partition("=")
            name = name.strip()
            if not sep or not name:
                raise ConfigError(f"override {item!r}: expected FIELD=VALUE, e.g. gc_tau=120")
            if name not in type(self).model_fields:
                raise ConfigError(f"override {item!r}: unknown field {name!r}")
            try:
                over[name] = json.loads(text)
            except json.JSONDecodeError:
                over[name] = text
        return validate(
            type(self), deep_merge(self.model_dump(), over), "experiment override", ConfigError
        )

    def phase_key(self) -> str:
        """Hash of the fields that fix phase 2's data (not the eval; phase 1's fields among
        them), and of the code of the stages that make them (:data:`_PHASE_CODE`): a cache
        built by other code is not reused."""
        return _key(self.model_dump(mode="json", exclude=set(_EVAL_FIELDS)), _PHASE_CODE)

    def phase1_key(self) -> str:
        """Hash of the fields that fix phase 1 (the expert logs and the bc policy) and of the
        code that makes them (:data:`_PHASE1_FIELDS`, :data:`_PHASE1_CODE`)."""
        return _key(self.model_dump(mode="json", include=set(_PHASE1_FIELDS)), _PHASE1_CODE)

    def label_key(self) -> str:
        """:meth:`phase1_key` with the second round's fields and code (the labelled runs and
        the bc trained again): a change of them keeps the expert's logs and the first bc."""
        fields = self.model_dump(mode="json", include=set(_PHASE1_FIELDS | _LABEL_FIELDS))
        return _key(fields, _PHASE1_CODE + _LABEL_CODE)

    def gc_key(self, member: int = 0) -> str:
        """:meth:`phase_key` with the gc training's own fields (and the ensemble member's
        index, from 1: member 0 keeps the key of a one-network gc)."""
        if self.gc_tau is None and not self.gc_train_overrides:
            key = self.phase_key()
        else:
            over = json.dumps(self.gc_train_overrides, sort_keys=True)
            blob = f"{self.phase_key()}|gc_tau={self.gc_tau}|{over}".encode()
            key = hashlib.sha256(blob).hexdigest()[:16]
        if self.gc_with_expert:
            key = hashlib.sha256(f"{key}|with_expert".encode()).hexdigest()[:16]
        if self.gc_from_bc != "none":
            key = hashlib.sha256(f"{key}|from_bc={self.gc_from_bc}".encode()).hexdigest()[:16]
        if member == 0:
            return key
        return hashlib.sha256(f"{key}|member={member}".encode()).hexdigest()[:16]

    def gc_seed(self, member: int) -> int:
        """Training seed of gc ensemble member ``member`` (0: the experiment's seed)."""
        return self.seed + 100 * member


SCALES: dict[str, Callable[[int], ExperimentConfig]] = {
    "quick": ExperimentConfig.quick,
    "medium": ExperimentConfig.medium,
    "large": ExperimentConfig.large,
    "paper": lambda seed: ExperimentConfig(seed=seed),
}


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
        "JoinConfig": relabel_cfg.JoinConfig,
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


def _process(
    st: dict[str, Any],
    logs: list[Path],
    lake: Path,
    cfg: ExperimentConfig,
    collision_cut_s: tuple[float, float] = (0.0, 0.0),
    labels: dict[Path, Path] | None = None,
    label_heads: tuple[str, ...] = ("yaw", "pitch"),
) -> None:
    """Ingest ``logs`` into ``lake``, smooth, relabel; ``labels`` (log -> its label file of
    ``t_ns, yaw_class, pitch_class``) override those logs' ``label_heads`` (one label file of
    them all, with their log ids, beside the lake)."""
    ids = {p: _call(f"ingest of {p}", st["ingest_log"], p, lake).log_id for p in logs}
    _call(f"odometry on {lake}", st["run_odometry"], lake)
    label_file = None
    if labels:
        label_file = lake.parent / f"{lake.name}.labels.parquet"
        parts = [pl.read_parquet(f).with_columns(log_id=pl.lit(ids[p])) for p, f in labels.items()]
        pl.concat(parts).write_parquet(label_file)
    join = st["JoinConfig"](collision_cut_s=collision_cut_s, label_heads=label_heads)
    rc = st["RelabelConfig"](
        tau=cfg.tau, seed=cfg.seed, split_by="log", join=join, labels=label_file
    )
    _call(f"relabel of {lake}", st["run_relabel"], lake, config=rc)


def _clear_experiment_lake(lake: Path, logs_root: Path) -> None:
    """Empty ``lake`` for a rebuilt phase, when every log in it came from ``logs_root`` (this
    experiment's); a lake holding other logs is refused, never emptied."""
    if not lake.exists():
        return
    db = Lake(lake)
    if db.has("logs"):
        root = logs_root.resolve()
        ours = (root.as_uri() + "/", str(root) + "/")  # source_uri is a file URI or a path
        other = [u for u in db.read("logs")["source_uri"].to_list() if not str(u).startswith(ours)]
        if other:
            raise ExperimentError(
                f"{lake} holds logs this experiment did not make (e.g. {other[0]}); a rebuilt "
                "phase would mix them in: give the experiment an empty --lake"
            )
    shutil.rmtree(lake)
    lake.mkdir(parents=True)


def _diversity(lake: Path, horizon: int, minutes_per_log: float) -> dict[str, float]:
    d = summarise_diversity(**read_diversity_inputs(lake, horizon))
    # collisions are terrain contacts, as in the closed-loop episodes; contacts with the
    # simulated world's boundary (a robot held against it counts one every 0.5 s) apart
    col = log_collisions(lake, ("terrain",))
    edge = log_collisions(lake, ("edge",))
    minutes = max(len(col) * minutes_per_log, 1e-9)
    d["collisions"] = float(sum(col.values()))
    d["logs"] = float(len(col))
    d["collisions_per_minute"] = d["collisions"] / minutes
    d["edge_contacts"] = float(sum(edge.values()))
    d["edge_contacts_per_minute"] = d["edge_contacts"] / minutes
    return d


def _cached(
    out: Path, name: str, key: str, fn: Callable[[], dict[str, Any]], log: Callable[[str], Any]
) -> dict[str, Any]:
    """``fn()``, or its result stored under ``out/cache/name.json`` by an earlier run of the
    same phase key (a rerun after changing only the evaluation does not redo the data)."""
    f = out / "cache" / f"{name}.json"
    if f.exists():
        doc = json.loads(f.read_text())
        if doc.get("key") == key:
            log(f"{name}: reusing {f}")
            value: dict[str, Any] = doc["value"]
            return value
    value = fn()
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps({"key": key, "value": value}, indent=1, default=float))
    return value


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

    key = config.phase_key()

    def train_cfg(kind: str, seed: int = config.seed, **extra: Any) -> Any:
        over = deep_merge(dict(config.train_overrides), {"model": {"kind": kind}, **extra})
        if kind == "gc":
            over = deep_merge(over, config.gc_train_overrides)
        return st["preset"](config.train_preset, seed=seed, **over)

    # ---- phase 1: expert logs, behaviour cloning
    def phase1() -> dict[str, Any]:
        t0 = time.perf_counter()
        logs = [
            _call("expert simulation", sim.simulate_log, out / "logs" / "expert", seed=config.seed,
                  minutes=config.expert_minutes, config=sim_cfg, run_index=i, world=world)
            for i in range(config.expert_logs)
        ]  # fmt: skip
        t_sim = time.perf_counter() - t0
        _process(st, logs, out / "lake_expert", config)
        t_proc = time.perf_counter() - t0 - t_sim
        bc = _call("bc training", st["run_train"], out / "lake_expert", out_dir=out / "runs",
                   config=train_cfg("bc"))  # fmt: skip
        return {"run_dir": str(bc.run_dir), "run_id": bc.run_id, "val_yaw": bc.val_acc_yaw,
                "val_pitch": bc.val_acc_pitch, "seconds": {"simulate": t_sim,
                "process": t_proc, "train": time.perf_counter() - t0 - t_sim - t_proc}}  # fmt: skip

    def label_round() -> dict[str, Any]:
        """The first bc's runs labelled by the expert; bc trained again on them and on the
        expert's own logs (``OUT/lake_bc``)."""
        t0 = time.perf_counter()
        collect = CollectConfig(
            seed=config.seed, minutes=config.label_minutes, n_logs=config.label_logs,
            first_run=200, world=config.world, explore=False, mc_samples=config.mc_samples,
            fence_margin_m=config.label_fence_m, label=True, action=config.label_action,
            altitude_ceiling_m=config.label_ceiling_m,
        )  # fmt: skip
        runs = simulate_exploration_logs(
            out / "logs" / "label", bc0["run_dir"], config=collect, sim_config=sim_cfg,
            world=world,
        )  # fmt: skip
        t_sim = time.perf_counter() - t0
        lake_bc = out / "lake_bc"
        _clear_experiment_lake(lake_bc, out / "logs")  # an earlier round's: not mixed in
        expert_logs = sorted((out / "logs" / "expert").glob("*.mcap"))
        labels = {p: sim.label_path(p) for p in runs}
        _process(st, [*expert_logs, *runs], lake_bc, config, labels=labels)
        t_proc = time.perf_counter() - t0 - t_sim
        bc = _call("bc training (labelled runs)", st["run_train"], lake_bc,
                   out_dir=out / "runs", config=train_cfg("bc"))  # fmt: skip
        return {"run_dir": str(bc.run_dir), "run_id": bc.run_id, "val_yaw": bc.val_acc_yaw,
                "val_pitch": bc.val_acc_pitch, "first_round": bc0["run_id"],
                "seconds": {**bc0["seconds"], "label_simulate": t_sim, "label_process": t_proc,
                "label_train": time.perf_counter() - t0 - t_sim - t_proc}}  # fmt: skip

    bc0 = bc = _cached(out, "phase1", config.phase1_key(), phase1, log)
    if config.label_logs:
        log(f"phase 1: first bc {bc0['run_id']} val yaw {bc0['val_yaw']:.2f}; labelled runs")
        bc = _cached(out, "phase1_label", config.label_key(), label_round, log)
    secs["phase1"] = float(sum(bc["seconds"].values()))
    log(f"phase 1: bc {bc['run_id']} val yaw {bc['val_yaw']:.2f}, {bc['seconds']}")

    def _pitch_labels(logs: list[Path]) -> tuple[dict[Path, Path] | None, tuple[str, ...]]:
        """The expert's pitch labels of phase 2's exploration ``logs``, where asked for."""
        if not config.explore_label_pitch:
            return None, ("yaw", "pitch")
        return {p: sim.label_path(p) for p in logs}, ("pitch",)

    # ---- phase 2: BC with and without exploration
    def phase2() -> dict[str, Any]:
        t0 = time.perf_counter()
        collect = CollectConfig(
            seed=config.seed, minutes=config.explore_minutes, n_logs=config.explore_logs,
            first_run=100, world=config.world, exploration=config.exploration,
            mc_samples=config.mc_samples, fence_margin_m=config.explore_fence_m,
            obstacle_shield=config.explore_shield, action=config.explore_action,
            altitude_ceiling_m=config.explore_ceiling_m, label=config.explore_label_pitch,
        )  # fmt: skip
        explore_logs = simulate_exploration_logs(
            out / "logs" / "explore", bc["run_dir"], config=collect, sim_config=sim_cfg,
            world=world,
        )  # fmt: skip
        plain = collect.model_copy(
            update={"explore": False, "n_logs": config.plain_logs or config.explore_logs,
                    "label": False}
        )  # fmt: skip
        plain_logs = simulate_exploration_logs(
            out / "logs" / "bc_plain", bc["run_dir"], config=plain, sim_config=sim_cfg,
            world=world,
        )  # fmt: skip
        t_sim = time.perf_counter() - t0
        for d in (lake, out / "lake_bc_plain"):  # a rebuilt phase 2 does not mix in the old
            _clear_experiment_lake(d, out / "logs")
        _process(st, explore_logs, lake, config, config.phase2_collision_cut_s,
                 *_pitch_labels(explore_logs))  # fmt: skip
        _process(st, plain_logs, out / "lake_bc_plain", config, config.phase2_collision_cut_s)
        return {"seconds": {"simulate": t_sim, "process": time.perf_counter() - t0 - t_sim}}

    p2 = _cached(out, "phase2", key, phase2, log)
    # measured on the lakes every run (seconds), so a change of measure needs no new data
    diversity = {
        "exploration": _diversity(lake, config.tau, config.explore_minutes),
        "bc_plain": _diversity(out / "lake_bc_plain", config.tau, config.explore_minutes),
    }
    # terrain collisions per simulated minute, exploration over plain bc (exact interval)
    ex, bcp = diversity["exploration"], diversity["bc_plain"]
    coll_ratio = rate_ratio(int(ex["collisions"]), ex["logs"] * config.explore_minutes,
                            int(bcp["collisions"]), bcp["logs"] * config.explore_minutes)  # fmt: skip
    secs["phase2"] = float(sum(p2["seconds"].values()))
    log(f"phase 2: {p2['seconds']}, diversity {json.dumps(diversity)}")

    # ---- phase 3: goal-conditioned policy, closed-loop evaluation
    gc_lake = lake
    if config.gc_with_expert:
        gc_lake = out / "lake_gc"

        def build_gc_lake() -> dict[str, Any]:
            t0 = time.perf_counter()
            _clear_experiment_lake(gc_lake, out / "logs")  # an earlier build's: not mixed in
            logs = [
                p for d in ("expert", "explore") for p in sorted((out / "logs" / d).glob("*.mcap"))
            ]
            explored = [p for p in logs if p.parent.name == "explore"]
            _process(st, logs, gc_lake, config, config.phase2_collision_cut_s,
                     *_pitch_labels(explored))  # fmt: skip
            return {"logs": len(logs), "seconds": time.perf_counter() - t0}

        built = _cached(out, "gc_lake", key, build_gc_lake, log)
        secs["gc_lake"] = float(built["seconds"])
        log(f"phase 3: gc lake {gc_lake} of {built['logs']} expert and exploration logs")

    def train_gc(member: int) -> dict[str, Any]:
        t0 = time.perf_counter()
        init = (
            {"run": bc["run_dir"], "freeze_backbone": config.gc_from_bc == "frozen"}
            if config.gc_from_bc != "none"
            else {}
        )
        cfg = train_cfg(
            "gc", config.gc_seed(member), data={"tau": config.gc_tau or config.tau}, init=init
        )
        gc = _call("gc training", st["run_train"], gc_lake, out_dir=out / "runs", config=cfg)
        return {"run_dir": str(gc.run_dir), "run_id": gc.run_id, "val_yaw": gc.val_acc_yaw,
                "val_pitch": gc.val_acc_pitch, "seconds": time.perf_counter() - t0}  # fmt: skip

    members = [
        _cached(out, "train_gc" + (f"_{i}" if i else ""), config.gc_key(i),
                functools.partial(train_gc, i), log)
        for i in range(config.gc_members)
    ]  # fmt: skip
    gc = members[0]
    gc_runs = [m["run_dir"] for m in members]
    secs["train_gc"] = float(sum(m["seconds"] for m in members))
    for m in members:
        log(f"phase 3: gc {m['run_id']} val yaw {m['val_yaw']:.2f} in {m['seconds']:.0f} s")
    ep = config.episode
    base = ClosedLoopConfig(
        trials=config.trials, seed=config.seed, env="reef", missions="goal", world=config.world,
        world_seed=config.seed, camera_wh=config.camera_wh, episode=ep,
        mission=MissionConfig(goal_range_m=config.goal_range_m),
        mc_samples=config.eval_mc_samples or config.mc_samples,
        goal_floor_m=config.gc_goal_floor_m,
    )  # fmt: skip
    t0 = time.perf_counter()
    res = {
        "gc": run_closed_loop(lake, policy="gc", run_dir=gc_runs, config=base,
                              json_path=out / "closed_loop_gc.json"),
        "direct": run_closed_loop(lake, policy="direct", config=base,
                                  json_path=out / "closed_loop_direct.json"),
    }  # fmt: skip
    clip, floor = config.gc_goal_clip_m, config.gc_goal_floor_m
    shown = {
        "goal_clip_m": clip,
        "goal_floor_m": None if floor is None else min(floor, clip or floor),
    }
    if clip is not None:
        res["gc_clip"] = run_closed_loop(
            lake, policy="gc", run_dir=gc_runs, json_path=out / "closed_loop_gc_clip.json",
            config=base.model_copy(update=shown),
        )  # fmt: skip
    comparison = compare(list(res["gc"].results), list(res["direct"].results), seed=config.seed)
    if clip is not None:
        comparison = {
            **comparison,
            **{f"clip_{k}": v for k, v in compare(
                list(res["gc_clip"].results), list(res["direct"].results), seed=config.seed
            ).items()},
        }  # fmt: skip
    secs["eval_pairs"] = time.perf_counter() - t0
    log(f"pairs: {secs['eval_pairs']:.0f} s, gc/direct coral {comparison['coral_ratio']}")
    # spliced waypoint missions along the exploration trajectories (sim world frame)
    t0 = time.perf_counter()
    mcfg = MissionConfig(n_waypoints=config.n_waypoints, spacing_m=config.spacing_m, margin_m=3.0,
                         collision_cut_s=config.collision_cut_s)  # fmt: skip
    trajs = read_trajectories(lake, frame="ground_truth", collision_cut_s=mcfg.collision_cut_s)
    env_reef = make_env(lake, base)
    missions = splice_missions(
        trajs, config.mission_trials, mcfg, config.seed, env_reef.backend.bounds
    )
    mission_cfg = base.model_copy(update={"missions": "spliced", "mission": mcfg,
                                          "trials": config.mission_trials})  # fmt: skip
    res["gc_missions"] = run_closed_loop(lake, policy="gc", run_dir=gc_runs, config=mission_cfg,
                                         missions=missions, json_path=out / "missions_gc.json")  # fmt: skip
    res["direct_missions"] = run_closed_loop(lake, policy="direct", config=mission_cfg,
                                             missions=missions, json_path=out / "missions_direct.json")  # fmt: skip
    if clip is not None:
        res["gc_clip_missions"] = run_closed_loop(
            lake, policy="gc", run_dir=gc_runs, missions=missions,
            config=mission_cfg.model_copy(update=shown),
            json_path=out / "missions_gc_clip.json",
        )  # fmt: skip
    secs["eval_missions"] = time.perf_counter() - t0
    # Replay vs Reef: same policy, same start, from logged poses of an exploration log
    t0 = time.perf_counter()
    log(f"missions: {secs['eval_missions']:.0f} s")
    agreement = _agreement(lake, gc_runs, base, trajs, config)
    secs["agreement"] = time.perf_counter() - t0

    from pipelines.closedloop import plots

    by: dict[str, list[Any]] = {
        k: list(res[k].results) for k in ("gc", "gc_clip", "direct") if k in res
    }
    figs = [
        plots.plot_coral_cumulative(by, out / "coral_cumulative.png"),
        plots.plot_trajectories(world, by, out / "trajectories.png"),
        plots.plot_mission(world, trajs, missions[0], res["gc_missions"].results[0],
                           out / "mission.png"),
    ]  # fmt: skip
    if "gc_clip_missions" in res:
        figs.append(plots.plot_mission(world, trajs, missions[0],
                                       res["gc_clip_missions"].results[0],
                                       out / "mission_gc_clip.png"))  # fmt: skip
    aggregates = {f"{k} ({v.eval_id})": v.aggregate for k, v in res.items()}
    report = out / "report.json"
    doc = {
        "config": config.model_dump(mode="json"),
        "runs": {"bc": bc["run_dir"], "gc": gc["run_dir"], "gc_members": gc_runs},
        "lineage": {"bc": _lineage(bc["run_dir"]), "gc_members": [_lineage(r) for r in gc_runs]},
        "bc_val": {"yaw": bc["val_yaw"], "pitch": bc["val_pitch"]},
        "gc_val": {"yaw": gc["val_yaw"], "pitch": gc["val_pitch"]},
        "gc_members_val": [{"yaw": m["val_yaw"], "pitch": m["val_pitch"]} for m in members],
        "phase_seconds": {"phase1": bc["seconds"], "phase2": p2["seconds"]},
        "aggregates": aggregates, "comparison_gc_vs_direct": comparison,
        "diversity": diversity, "collision_rate_ratio": coll_ratio.as_dict(),
        "agreement": agreement, "seconds": secs, "environment": environment(),
        "eval_ids": {k: v.eval_id for k, v in res.items()},
    }  # fmt: skip
    report.write_text(json.dumps(doc, indent=1, sort_keys=True, default=float))
    from pipelines.closedloop.report_md import experiment_markdown

    (out / "experiment.md").write_text(experiment_markdown(json.loads(report.read_text())))
    return ExperimentSummary(
        lake, out, {"bc": bc["run_dir"], "gc": gc["run_dir"]}, aggregates, comparison,
        diversity, agreement, report, figs, secs,
    )  # fmt: skip


def _lineage(run_dir: str | Path) -> dict[str, Any]:
    """What a training run read and made (its ``run.json``): the data's and the weights'
    SHA-256, the code version and the numeric environment, so that two builds of the same seed
    can be compared stage by stage (frames, samples, splits)."""
    f = Path(run_dir) / "run.json"
    if not f.exists():
        return {}
    run = json.loads(f.read_text())
    keys = (
        "data_hash",
        "table_hashes",
        "weights_sha256",
        "code_version",
        "split_id",
        "environment",
    )
    return {k: run[k] for k in keys if k in run}


def _agreement(
    lake: Path,
    gc_runs: list[str],
    base: ClosedLoopConfig,
    trajs: list[Any],
    config: ExperimentConfig,
) -> list[dict[str, Any]]:
    """gc from logged starts (position, heading and depth of the logged frame there) toward a
    logged pose ~10 s later, in Reef and in Replay (ground truth poses of the exploration
    logs): waypoints reached, end reasons, out-of-support steps, and how far the frames
    Replay showed were from the pose (mean and max, metres and degrees)."""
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
    rb = replay.backend
    assert isinstance(rb, ReplayBackend)
    pol = make_policy("gc", gc_runs, base)  # each episode starts by resetting it
    out = []
    for i, m in enumerate(ms):
        j = rb.nearest(np.asarray(m.start_xy), m.start_yaw)
        if j is not None:  # both start where the log was, at its depth
            m = dataclasses.replace(m, start_z=float(rb.data.z[j]))
        a = run_episode(reef, pol, m, seed=i)
        b = run_episode(replay, pol, m, seed=i)
        k = np.asarray(rb.matches[: len(b.trace["x"])], dtype=np.int64)
        dp = np.hypot(rb.data.xy[k, 0] - np.asarray(b.trace["x"])[: len(k)],
                      rb.data.xy[k, 1] - np.asarray(b.trace["y"])[: len(k)])  # fmt: skip
        dyaw = np.degrees(np.abs(wrap_angle(rb.data.yaw[k] - np.asarray(b.trace["yaw"])[: len(k)])))
        out.append({
            "mission": m.as_dict(), "reef_waypoints": a.waypoints_reached,
            "replay_waypoints": b.waypoints_reached, "reef_end": a.end_reason,
            "replay_end": b.end_reason, "replay_out_of_support": b.out_of_support,
            "agree": a.waypoints_reached == b.waypoints_reached,
            "in_support": b.out_of_support == 0,
            "final_gap_m": float(np.hypot(a.trace["x"][-1] - b.trace["x"][-1], a.trace["y"][-1] - b.trace["y"][-1])),
            "match_m": [float(dp.mean()), float(dp.max())] if len(k) else [],
            "match_deg": [float(dyaw.mean()), float(dyaw.max())] if len(k) else [],
        })  # fmt: skip
    return out
