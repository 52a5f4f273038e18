"""Register the environments with gymnasium: ``nav2goal/Reef-v0`` and ``nav2goal/Replay-v0``."""

from __future__ import annotations

import gymnasium as gym

__all__ = ["REEF_ID", "REPLAY_ID", "register_envs"]

REEF_ID = "nav2goal/Reef-v0"
REPLAY_ID = "nav2goal/Replay-v0"


def register_envs() -> None:
    """Idempotent: ``gym.make(REEF_ID, preset="calm", world_seed=0, goal=..., start=...)``."""
    if REEF_ID not in gym.registry:
        gym.register(REEF_ID, entry_point="pipelines.closedloop.reef:ReefEnv")
    if REPLAY_ID not in gym.registry:
        gym.register(REPLAY_ID, entry_point="pipelines.closedloop.replay:ReplayEnv")
