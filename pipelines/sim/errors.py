"""Errors of the simulator, each naming what is wrong."""

from __future__ import annotations

__all__ = ["SimError", "UnknownPresetError", "WorldMetadataError", "PolicyOutputError"]


class SimError(Exception):
    """Base class of the simulator's errors."""


class UnknownPresetError(SimError, ValueError):
    """A world preset name that does not exist."""

    def __init__(self, name: str, known: list[str]) -> None:
        super().__init__(f"unknown world preset {name!r}; known presets: {', '.join(known)}")
        self.name = name


class WorldMetadataError(SimError, ValueError):
    """MCAP metadata that cannot rebuild a world (missing or malformed field)."""

    def __init__(self, field: str, detail: str) -> None:
        super().__init__(f"nav2goal.world metadata field {field!r}: {detail}")
        self.field = field


class PolicyOutputError(SimError, ValueError):
    """A policy returned something that is not two distributions over 7 classes."""

    def __init__(self, policy: str, detail: str) -> None:
        super().__init__(f"policy {policy}: {detail}")
