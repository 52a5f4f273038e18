"""Hindsight relabelling: ``samples`` (frames + actions + poses, segmented), ``goals``
(future poses in the body frame, per the paper) and ``splits``, from the lake."""

from pipelines.relabel.config import JoinConfig, RelabelConfig
from pipelines.relabel.errors import InputError, LabelFileError, RelabelError
from pipelines.relabel.flow import RelabelSummary, run_relabel
from pipelines.relabel.goals import GoalBatch, body_frame_goal, goal_seed, polar, sample_goals
from pipelines.relabel.sampler import GoalSampler, goals_frame

__all__ = [
    "GoalBatch",
    "GoalSampler",
    "InputError",
    "JoinConfig",
    "LabelFileError",
    "RelabelConfig",
    "RelabelError",
    "RelabelSummary",
    "body_frame_goal",
    "goal_seed",
    "goals_frame",
    "polar",
    "run_relabel",
    "sample_goals",
]
