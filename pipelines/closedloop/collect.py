"""Phase-2 data collection: the behaviour policy with uncertainty-guided exploration swims in
the simulator and writes MCAP logs (through the simulator's public ``simulate_log``).

The simulator's CLI calls :func:`simulate_exploration_logs` for ``simulate-logs --policy RUN
--explore``. Exploration draws its branch (``ExplorationConfig.draw = "branch"``), so each
logged ``/cmd/action`` carries the contract's source: ``exploration`` where the exploration
action was taken, else ``policy`` (:func:`set_action_sources` writes them into the log, as the
simulator's log writer stamps one source per run).
"""

from __future__ import annotations

import importlib
import os
import struct
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipelines.closedloop.config import ExplorationConfig
from pipelines.closedloop.errors import PolicyError, SimulatorUnavailableError
from pipelines.closedloop.exploration import ExploringPolicy
from pipelines.closedloop.policies import GoalFreePolicy, load_trained_policy
from pipelines.policy import Policy, classes_from_probs, one_hot

__all__ = [
    "CollectConfig",
    "MeanClassPolicy",
    "exploring_policy",
    "set_action_sources",
    "simulate_exploration_logs",
]

ACTION_TOPIC = "/cmd/action"


class CollectConfig(BaseModel):
    """How many logs, how long, in which world, with or without exploration."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, description="world seed; run i uses run_index first_run + i")
    minutes: float = Field(5.0, gt=0.0)
    n_logs: int = Field(1, ge=1)
    first_run: int = Field(0, ge=0, description="run_index of the first log")
    world: str = "calm"
    explore: bool = True
    exploration: ExplorationConfig = ExplorationConfig(draw="branch")
    #: closer than this to the world's edge (m) the simulator's fence steers back to the centre
    #: (``SimConfig.fence_margin_m``; logged as source 'expert'); None: no fence, the paper
    fence_margin_m: float | None = Field(None, gt=0.0)
    #: where terrain ahead is too steep to climb in time the expert's avoidance turn steers
    #: (``SimConfig.obstacle_shield``; logged as source 'expert'); False: none, the paper
    obstacle_shield: bool = False
    #: higher than this above the terrain below (m) the expert's terrain following steers the
    #: pitch (``SimConfig.altitude_ceiling_m``; logged as source 'expert'); None: none, the paper
    altitude_ceiling_m: float | None = Field(None, gt=0.0)
    #: the expert labels every frame the policy saw (``pipelines.sim.simulate_log(label=True)``:
    #: a Parquet file beside each log, ``pipelines.sim.label_path``); the log keeps what ran
    label: bool = False
    #: how the policy's distributions become the run's classes: 'sample', a seeded draw (the
    #: simulator's rule), or 'mean', the rounded expected class, as the closed-loop episodes
    #: drive (``EpisodeConfig.action``; after the exploration's mixing)
    action: Literal["sample", "mean"] = "sample"
    mc_samples: int | None = Field(None, ge=1)
    torch_threads: int | None = Field(1, ge=1, description="torch threads of the policy")


class MeanClassPolicy:
    """Drives with the rounded expected class of ``policy``'s distributions (one-hot out, so
    any draw from them gives that class)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def reset(self) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        yaw, pitch = self.policy.predict(image, goal)
        yc, pc = classes_from_probs(yaw, pitch, mean=True)
        return one_hot(yc), one_hot(pc)


def exploring_policy(
    run_dir: str | Path | Policy,
    exploration: ExplorationConfig | None = None,
    *,
    control_hz: float = 6.0,
    mc_samples: int | None = None,
    torch_threads: int | None = 1,
) -> ExploringPolicy:
    """The behaviour (bc) policy of ``run_dir`` wrapped in the paper's exploration (drawing
    its branch by default, so each step knows its source)."""
    base: Policy
    if isinstance(run_dir, (str, Path)):
        opts: dict[str, Any] = {} if mc_samples is None else {"n_samples": mc_samples}
        base = GoalFreePolicy(load_trained_policy(run_dir, threads=torch_threads, **opts))
    else:
        base = run_dir
    return ExploringPolicy(base, exploration or ExplorationConfig(draw="branch"), control_hz)


def set_action_sources(
    path: str | Path, sources: list[str], keep: tuple[str, ...] = ("expert",)
) -> int:
    """Rewrite the ``/cmd/action`` messages of MCAP log ``path`` (in file order) with
    ``sources`` (one per message; the source is the message's last CDR field), every other
    record copied as is; a message whose source is in ``keep`` stays as logged (the steps the
    simulator's fence steered, ``SimConfig.fence_margin_m``). Returns how many changed.
    Deterministic: same input, same bytes."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    p = Path(path)
    tmp = p.with_name(p.name + ".sources.tmp")
    changed = k = 0
    with p.open("rb") as fin, tmp.open("wb") as fout:
        reader = make_reader(fin)
        header = reader.get_header()
        w = Writer(fout, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        chans: dict[int, int] = {}
        for schema, ch, msg in reader.iter_messages(log_time_order=False):
            if ch.id not in chans:
                sid = 0
                if schema is not None:
                    if schema.id not in schemas:
                        schemas[schema.id] = w.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    sid = schemas[schema.id]
                chans[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, sid, dict(ch.metadata)
                )
            data = msg.data
            if ch.topic == ACTION_TOPIC:
                if k >= len(sources):
                    raise PolicyError(f"{p}: more {ACTION_TOPIC} messages than {len(sources)}")
                data, did = _with_source(data, sources[k], p, keep)
                changed += did
                k += 1
            w.add_message(chans[ch.id], msg.log_time, data, msg.publish_time, msg.sequence)
        for md in reader.iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        for at in reader.iter_attachments():
            w.add_attachment(at.create_time, at.log_time, at.name, at.media_type, at.data)
        w.finish()  # type: ignore[no-untyped-call]
    if k != len(sources):
        tmp.unlink()
        raise PolicyError(f"{p}: {k} {ACTION_TOPIC} messages for {len(sources)} sources")
    os.replace(tmp, p)
    return changed


def _with_source(data: bytes, source: str, path: Path, keep: tuple[str, ...]) -> tuple[bytes, int]:
    """CDR bytes with the trailing string field replaced by ``source`` (unless it is one of
    ``keep``)."""
    for old in ("policy", "exploration", "expert", "label"):
        tail = struct.pack("<I", len(old) + 1) + old.encode() + b"\0"
        if data.endswith(tail):
            if old == source or old in keep:
                return data, 0
            new = struct.pack("<I", len(source) + 1) + source.encode() + b"\0"
            return data[: -len(tail)] + new, 1
    raise PolicyError(f"{path}: an {ACTION_TOPIC} message does not end in a known source")


def simulate_exploration_logs(
    out_dir: str | Path,
    policy_run: str | Path | Policy,
    *,
    config: CollectConfig,
    sim_config: Any = None,
    world: Any = None,
) -> list[Path]:
    """Swim ``n_logs`` runs of ``minutes`` with the behaviour policy (exploring when
    ``config.explore``); exploration is reseeded per run (seed, run index)."""
    try:
        sim = importlib.import_module("pipelines.sim")
    except ImportError as e:
        raise SimulatorUnavailableError(f"pipelines.sim is not available: {e}") from None
    guards: dict[str, Any] = (
        {"fence_margin_m": config.fence_margin_m} if config.fence_margin_m else {}
    )
    if config.obstacle_shield:
        guards["obstacle_shield"] = True
    if config.altitude_ceiling_m is not None:
        guards["altitude_ceiling_m"] = config.altitude_ceiling_m
    if guards:
        sim_config = (sim_config or sim.SimConfig()).model_copy(update=guards)
    hz = float(sim_config.control_hz) if sim_config is not None else 6.0
    if isinstance(policy_run, ExploringPolicy):  # already wrapped: drive it as it is
        policy: Policy = policy_run
    elif config.explore:
        policy = exploring_policy(
            policy_run, config.exploration, control_hz=hz, mc_samples=config.mc_samples,
            torch_threads=config.torch_threads,
        )  # fmt: skip
    elif isinstance(policy_run, (str, Path)):
        opts: dict[str, Any] = {} if config.mc_samples is None else {"n_samples": config.mc_samples}
        policy = GoalFreePolicy(
            load_trained_policy(policy_run, threads=config.torch_threads, **opts)
        )
    else:
        policy = policy_run
    w = world if world is not None else sim.World.from_preset(config.world, config.seed)
    driver = MeanClassPolicy(policy) if config.action == "mean" else policy
    paths = []
    for i in range(config.n_logs):
        run = config.first_run + i
        reset = getattr(policy, "reset", None)
        if isinstance(policy, ExploringPolicy):
            policy.reset(config.exploration.seed * 1_000_003 + run)
        elif callable(reset):
            reset()
        path = sim.simulate_log(
            out_dir, seed=config.seed, minutes=config.minutes, policy=driver,
            config=sim_config, run_index=run, world=w, label=config.label,
        )  # fmt: skip
        if isinstance(policy, ExploringPolicy) and policy.config.draw == "branch":
            set_action_sources(path, [h.source for h in policy.history])
        paths.append(path)
    return paths
