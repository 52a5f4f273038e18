"""Phase-2 data collection: the behaviour policy with uncertainty-guided exploration swims in
the simulator and writes MCAP logs (through the simulator's public ``simulate_log``).

The simulator's CLI can call :func:`exploring_policy` for ``simulate-logs --policy RUN
--explore``; :func:`simulate_exploration_logs` is the whole collection as one function.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from pipelines.closedloop.config import ExplorationConfig
from pipelines.closedloop.errors import SimulatorUnavailableError
from pipelines.closedloop.exploration import ExploringPolicy
from pipelines.closedloop.policies import GoalFreePolicy, load_trained_policy
from pipelines.policy import Policy

__all__ = ["CollectConfig", "exploring_policy", "simulate_exploration_logs"]


class CollectConfig(BaseModel):
    """How many logs, how long, in which world, with or without exploration."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, description="world seed; run i uses run_index first_run + i")
    minutes: float = Field(5.0, gt=0.0)
    n_logs: int = Field(1, ge=1)
    first_run: int = Field(0, ge=0, description="run_index of the first log")
    world: str = "calm"
    explore: bool = True
    exploration: ExplorationConfig = ExplorationConfig()
    mc_samples: int | None = Field(None, ge=1)


def exploring_policy(
    run_dir: str | Path | Policy,
    exploration: ExplorationConfig | None = None,
    *,
    control_hz: float = 6.0,
    mc_samples: int | None = None,
) -> ExploringPolicy:
    """The behaviour (bc) policy of ``run_dir`` wrapped in the paper's exploration."""
    base: Policy
    if isinstance(run_dir, (str, Path)):
        opts: dict[str, Any] = {} if mc_samples is None else {"n_samples": mc_samples}
        base = GoalFreePolicy(load_trained_policy(run_dir, **opts))
    else:
        base = run_dir
    return ExploringPolicy(base, exploration or ExplorationConfig(), control_hz)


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
    hz = float(sim_config.control_hz) if sim_config is not None else 6.0
    if config.explore:
        policy: Policy = exploring_policy(
            policy_run, config.exploration, control_hz=hz, mc_samples=config.mc_samples
        )
    elif isinstance(policy_run, (str, Path)):
        opts: dict[str, Any] = {} if config.mc_samples is None else {"n_samples": config.mc_samples}
        policy = GoalFreePolicy(load_trained_policy(policy_run, **opts))
    else:
        policy = policy_run
    w = world if world is not None else sim.World.from_preset(config.world, config.seed)
    paths = []
    for i in range(config.n_logs):
        run = config.first_run + i
        reset = getattr(policy, "reset", None)
        if isinstance(policy, ExploringPolicy):
            policy.reset(config.exploration.seed * 1_000_003 + run)
        elif callable(reset):
            reset()
        paths.append(
            sim.simulate_log(
                out_dir, seed=config.seed, minutes=config.minutes, policy=policy,
                config=sim_config, run_index=run, world=w,
            )
        )  # fmt: skip
    return paths
