"""Closed-loop evaluation: environments, policies, exploration, missions and the paper's
experiments. Policies are judged by driving (gymnasium environments), not by predicting.

Importing the package registers ``nav2goal/Reef-v0`` and ``nav2goal/Replay-v0`` with
gymnasium."""

from __future__ import annotations

from pipelines.closedloop.registration import REEF_ID, REPLAY_ID, register_envs

register_envs()

__all__ = ["REEF_ID", "REPLAY_ID", "register_envs"]
