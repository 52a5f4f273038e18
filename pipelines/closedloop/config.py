"""Configuration of closed-loop evaluation: exploration, episodes, missions, Replay.

Units: metres, seconds, radians (fields named ``*_deg`` are degrees). Every model is frozen
and validated on construction; :func:`validated` turns pydantic's errors into one line naming
the field.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pipelines.closedloop.errors import ConfigError
from pipelines.configs import validate

__all__ = [
    "DirectConfig",
    "EpisodeConfig",
    "ExplorationConfig",
    "MissionConfig",
    "ReplayConfig",
    "ClosedLoopConfig",
    "config_hash",
    "validated",
]

_FROZEN = ConfigDict(frozen=True, extra="forbid")
M = TypeVar("M", bound=BaseModel)


class ExplorationConfig(BaseModel):
    """The paper's uncertainty-guided exploration (section "Uncertainty Guided Exploration").

    An exploration yaw class is drawn from ``Categorical(p_expl)`` and held for
    ``T ~ Uniform[t_lo_s, t_hi_s]`` seconds; the policy's yaw distribution ``f`` is mixed with
    its one-hot ``f_expl`` as ``(1 - w) f + w f_expl``, ``w = 1 - exp(-0.5 (H(f) / B)^2)``,
    ``H`` in nats and ``B = bandwidth_nats``.
    """

    model_config = _FROZEN

    p_expl: tuple[float, float, float, float, float, float, float] = (
        0.16, 0.16, 0.16, 0.04, 0.16, 0.16, 0.16,
    )  # fmt: skip
    t_lo_s: float = Field(2.0, gt=0.0, description="shortest hold of an exploration action")
    t_hi_s: float = Field(6.0, gt=0.0, description="longest hold of an exploration action")
    bandwidth_nats: float = Field(1.0, gt=0.0, description="B of the entropy gate, nats")
    seed: int = Field(0, ge=0)
    #: ``mixture``: return the mixed distribution; ``branch``: with probability w return the
    #: exploration action (one-hot), else the policy's distribution. Sampling the returned
    #: distribution gives the same mixture either way; ``branch`` knows which was taken (the
    #: logged action's source, 'exploration' or 'policy').
    draw: Literal["mixture", "branch"] = "mixture"

    @field_validator("p_expl")
    @classmethod
    def _probs(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        a = np.asarray(v, dtype=np.float64)
        if np.any(a < 0) or not np.isfinite(a).all() or abs(a.sum() - 1.0) > 1e-6:
            raise ValueError(f"must be 7 non-negative numbers summing to 1, got {v}")
        return v

    @model_validator(mode="after")
    def _range(self) -> ExplorationConfig:
        if self.t_hi_s < self.t_lo_s:
            raise ValueError(f"t_hi_s={self.t_hi_s} is below t_lo_s={self.t_lo_s}")
        return self


class DirectConfig(BaseModel):
    """The greedy baseline: yaw class = clip(round(gain * bearing), -3, 3), pitch 0."""

    model_config = _FROZEN

    gain_per_rad: float = Field(
        3.0 / np.deg2rad(45.0), gt=0.0, description="yaw classes per radian of goal bearing"
    )


class EpisodeConfig(BaseModel):
    """How an episode runs and ends (both environments)."""

    model_config = _FROZEN

    control_hz: float = Field(6.0, gt=0.0, description="policy steps per second")
    reach_m: float = Field(2.0, gt=0.0, description="a waypoint within this is reached")
    #: time limit = time_slack * (mission length / speed) + time_margin_s
    time_slack: float = Field(3.0, ge=1.0)
    time_margin_s: float = Field(20.0, ge=0.0)
    speed_mps: float = Field(0.41, gt=0.0, description="nominal forward speed for the limit")
    #: how a policy's two distributions become classes: the expected class rounded ('mean': a
    #: command proportional to the distribution, as the paper converts its predictions to
    #: actuator commands), the most likely class, or a seeded sample. The medium-scale gc over
    #: the 30 Reef pairs: 'mean' reached 0.97 with 0.03 collisions, 'argmax' 0.47 with 0.23
    #: (its pitch argmax stayed 'level' on every step: the climbs were likely, never likeliest).
    #: 'mode': the pitch as 'mean', the yaw the expected class of its likeliest mode alone
    #: (``episode.mode_class``), so that two intentions are not averaged
    action: Literal["argmax", "sample", "mean", "mode"] = Field(
        "mean",
        description="class from the distributions: the rounded mean, argmax, a seeded sample,"
        " or the mean with the yaw of its likeliest mode",
    )
    #: the pitch is at least the highest climb whose upper-tail probability reaches this
    #: (pipelines.policy.classes_from_probs; None: the action rule alone)
    climb_tail: float | None = Field(None, gt=0.0, le=1.0)
    edge_margin_m: float = Field(1.0, ge=0.0, description="closer to the map edge ends it")
    start_altitude_m: float = Field(1.5, gt=0.0, description="start this high above terrain")
    coral_stride: int = Field(8, ge=1, description="pixel stride of the coral-visible rays")


class MissionConfig(BaseModel):
    """Random start/goal pairs and waypoint missions (world metres)."""

    model_config = _FROZEN

    goal_range_m: tuple[float, float] = (15.0, 30.0)
    n_waypoints: int = Field(10, ge=1)
    #: spliced missions: a waypoint every this much path along logged trajectories
    spacing_m: float = Field(6.0, gt=0.0)
    #: a splice joins a trajectory point within this distance ...
    splice_radius_m: float = Field(3.0, gt=0.0)
    #: ... whose heading differs by at most this
    splice_heading_deg: float = Field(45.0, gt=0.0, le=180.0)
    #: random missions: consecutive waypoints this far apart
    random_leg_m: tuple[float, float] = (5.0, 10.0)
    #: keep starts and waypoints this far from the map's edges
    margin_m: float = Field(12.0, ge=0.0)
    #: spliced missions: leave out of the logged trajectories the stretch from this many
    #: seconds before each logged collision to this many after (simulated logs record them)
    collision_cut_s: tuple[float, float] = (0.0, 0.0)

    @model_validator(mode="after")
    def _ranges(self) -> MissionConfig:
        if min(self.collision_cut_s) < 0:
            raise ValueError(f"collision_cut_s={self.collision_cut_s} must not be negative")
        for name in ("goal_range_m", "random_leg_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name}={getattr(self, name)} must satisfy 0 < lo <= hi")
        return self


class ReplayConfig(BaseModel):
    """Replay: observations are logged front frames nearest in position and heading."""

    model_config = _FROZEN

    pos_tol_m: float = Field(1.0, gt=0.0, description="nearest frame farther is out of support")
    yaw_tol_deg: float = Field(30.0, gt=0.0, le=180.0, description="heading tolerance")
    #: metres of position a radian of heading is worth in the nearest-frame search
    yaw_weight_m_per_rad: float = Field(1.0, ge=0.0)
    #: depth tolerance (m): a logged frame further in depth is not a match (the nearest is
    #: still chosen horizontally and by heading); None: depth is not matched
    z_tol_m: float | None = Field(None, gt=0.0)
    #: poses of the frames: smoothed ``samples`` (any log) or ``ground_truth`` (simulated)
    pose_source: Literal["samples", "ground_truth"] = "samples"
    #: robot model of the replayed motion (same meaning as the simulator's robot config)
    yaw_rate_per_class_deg: float = Field(8.0, gt=0.0)
    yaw_tau_s: float = Field(0.6, gt=0.0)
    thrust_mps: float = Field(0.41, gt=0.0)


class ClosedLoopConfig(BaseModel):
    """Everything that fixes the numbers of a closed-loop evaluation (with its seed)."""

    model_config = _FROZEN

    trials: int = Field(30, ge=1)
    seed: int = Field(0, ge=0)
    env: Literal["reef", "replay"] = "reef"
    missions: Literal["goal", "spliced", "random"] = "goal"
    world: str = Field("calm", description="simulator preset of the Reef world")
    world_seed: int | None = Field(None, description="world seed; None: the lake's first log's")
    camera_wh: tuple[int, int] = Field((160, 120), description="Reef camera width, height px")
    episode: EpisodeConfig = EpisodeConfig()
    mission: MissionConfig = MissionConfig()
    replay: ReplayConfig = ReplayConfig()
    direct: DirectConfig = DirectConfig()
    mc_samples: int | None = Field(None, ge=1, description="override of a trained policy's")
    #: gc only: the goal the policy sees is clipped to this range (m), its direction kept
    goal_clip_m: float | None = Field(None, gt=0.0)
    #: gc only: a nearer goal is shown at this range (m), its direction kept
    #: (``policies.GoalClipPolicy``: the pull of a near cartesian goal fades)
    goal_floor_m: float | None = Field(None, gt=0.0)
    #: gc only: a behaviour (bc) run whose distributions, raised to ``behaviour_weight``,
    #: multiply the gc's (``policies.BehaviourPriorPolicy``); None: the gc alone
    behaviour_run: str | None = None
    behaviour_weight: float = Field(1.0, ge=0.0)
    behaviour_heads: tuple[Literal["yaw", "pitch"], ...] = ("yaw", "pitch")


def validated(model: type[M], data: dict[str, Any], source: str) -> M:
    """``model.model_validate(data)``, raising :class:`ConfigError` naming the field."""
    return validate(model, data, source, ConfigError)


def config_hash(config: BaseModel) -> str:
    """SHA-256 (16 hex) of a config's canonical JSON."""
    blob = json.dumps(config.model_dump(mode="json"), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
