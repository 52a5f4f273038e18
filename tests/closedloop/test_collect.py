"""Phase-2 collection: an uncertain behaviour policy with exploration swims in the simulator
and writes real MCAP logs; the same seeds give the same bytes, another exploration seed not."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from pipelines.closedloop.collect import CollectConfig, simulate_exploration_logs
from pipelines.closedloop.config import ExplorationConfig
from pipelines.policy import one_hot
from tests.closedloop.conftest import SMALL, mcap_metadata

pytestmark = pytest.mark.slow


class Unsure:
    """A behaviour policy with no yaw preference (maximal entropy), pitch level."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        assert image.ndim == 3 and goal is None
        return np.ones(7) / 7, one_hot(0)


def test_exploration_logs_are_deterministic(tmp_path: Path, world: object) -> None:
    cfg = CollectConfig(seed=3, minutes=0.05, n_logs=1, exploration=ExplorationConfig(seed=1))
    sim = SMALL.model_copy(update={"render_down": False})
    a = simulate_exploration_logs(tmp_path / "a", Unsure(), config=cfg, sim_config=sim, world=world)
    b = simulate_exploration_logs(tmp_path / "b", Unsure(), config=cfg, sim_config=sim, world=world)
    assert a[0].read_bytes() == b[0].read_bytes()
    other = cfg.model_copy(update={"exploration": ExplorationConfig(seed=2)})
    c = simulate_exploration_logs(
        tmp_path / "c", Unsure(), config=other, sim_config=sim, world=world
    )
    assert c[0].read_bytes() != a[0].read_bytes()
    with a[0].open("rb") as f:
        topics = [ch.topic for _, ch, _ in make_reader(f).iter_messages()]
    assert topics.count("/cmd/action") == 18  # 3 s at 6 Hz


def test_logged_sources_say_where_exploration_was_taken(tmp_path: Path, world: object) -> None:
    """Branch draws: each /cmd/action carries 'exploration' exactly where the wrapper took the
    exploration action, 'policy' elsewhere (the lake contract's action sources)."""
    from mcap_ros2.reader import read_ros2_messages

    from pipelines.closedloop.collect import exploring_policy

    cfg = CollectConfig(seed=3, minutes=0.1, n_logs=1, first_run=4)
    assert cfg.exploration.draw == "branch"
    sim = SMALL.model_copy(update={"render_down": False})
    pol = exploring_policy(Unsure(), cfg.exploration)
    (path,) = simulate_exploration_logs(tmp_path, pol, config=cfg, sim_config=sim, world=world)
    logged = [m.ros_msg for m in read_ros2_messages(str(path), topics=["/cmd/action"])]
    assert [m.source for m in logged] == [h.source for h in pol.history]
    assert {m.source for m in logged} == {"exploration", "policy"}
    for m, h in zip(logged, pol.history, strict=True):  # an exploration step executes its class
        if m.source == "exploration":
            assert m.yaw_class == h.expl_class


class Sure:
    """A confident behaviour policy that never turns: exploration's gate stays almost shut."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        yaw = np.full(7, 1e-3)
        yaw[3] = 1.0
        return yaw / yaw.sum(), one_hot(0)


def test_fenced_steps_keep_the_expert_source(tmp_path: Path, world: object) -> None:
    """With ``fence_margin_m`` the steps the fence steered are logged as 'expert' (the source
    rewrite after the run keeps them); the others carry the exploration wrapper's source."""
    import json

    from mcap_ros2.reader import read_ros2_messages

    from pipelines.closedloop.collect import exploring_policy

    cfg = CollectConfig(seed=3, minutes=3.0, n_logs=1, fence_margin_m=12.0)
    sim = SMALL.model_copy(update={"render_down": False})
    pol = exploring_policy(Sure(), cfg.exploration)
    (path,) = simulate_exploration_logs(tmp_path, pol, config=cfg, sim_config=sim, world=world)
    logged = [m.ros_msg.source for m in read_ros2_messages(str(path), topics=["/cmd/action"])]
    assert len(logged) == len(pol.history) == 3 * 60 * 6
    fenced = [i for i, s in enumerate(logged) if s == "expert"]
    assert fenced, "a straight swimmer for 3 min meets the fence"
    assert all(logged[i] == pol.history[i].source for i in range(len(logged)) if i not in fenced)
    assert logged[fenced[-1] + 1 :].count("policy") > 0  # the policy drives again after the turn
    meta = mcap_metadata(path)
    assert meta["nav2goal.run"]["fence_margin_m"] == "12.0"
    kinds = [c[1] for c in json.loads(meta["nav2goal.run"]["collisions_json"])]
    assert "edge" not in kinds


class SureDiver(Sure):
    """:class:`Sure`, always pitching down: it swims into the reef."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return super().predict(image, goal)[0], one_hot(-2)


def _guarded_minute(
    tmp_path: Path, world: object, policy: Sure, **guard: Any
) -> tuple[list[Any], list[Any], dict[str, dict[str, str]]]:
    """One simulated minute of ``policy`` with exploration and the simulator guard ``guard``
    (a ``CollectConfig`` field): the logged ``/cmd/action`` messages, the exploration
    wrapper's history and the log's metadata records."""
    from mcap_ros2.reader import read_ros2_messages

    from pipelines.closedloop.collect import exploring_policy

    cfg = CollectConfig(seed=3, minutes=1.0, n_logs=1, **guard)
    sim = SMALL.model_copy(update={"render_down": False})
    pol = exploring_policy(policy, cfg.exploration)
    (path,) = simulate_exploration_logs(tmp_path, pol, config=cfg, sim_config=sim, world=world)
    logged = [m.ros_msg for m in read_ros2_messages(str(path), topics=["/cmd/action"])]
    meta = mcap_metadata(path)
    return logged, list(pol.history), meta


def test_shielded_steps_keep_the_expert_source(tmp_path: Path, world: object) -> None:
    """With ``obstacle_shield`` the steps the expert's avoidance took over are logged as
    'expert' with its full climb (the source rewrite keeps them), the others keep the
    wrapper's sources, and the diving policy never touches the reef."""
    import json

    logged, history, meta = _guarded_minute(tmp_path, world, SureDiver(), obstacle_shield=True)
    shielded = [i for i, m in enumerate(logged) if m.source == "expert"]
    assert shielded, "a diver meets the reef within a minute"
    assert all(logged[i].pitch_class == 3 and abs(logged[i].yaw_class) == 3 for i in shielded)
    others = [i for i in range(len(logged)) if i not in shielded]
    assert all(logged[i].source == history[i].source for i in others)
    assert all(logged[i].pitch_class == -2 for i in others)  # the policy drives between
    assert meta["nav2goal.run"]["obstacle_shield"] == "true"
    assert json.loads(meta["nav2goal.run"]["collisions_json"]) == []


class SureClimber(Sure):
    """:class:`Sure`, always pitching up: it climbs away from the reef."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return super().predict(image, goal)[0], one_hot(2)


def test_ceiling_steps_keep_the_expert_source(tmp_path: Path, world: object) -> None:
    """With ``altitude_ceiling_m`` the steps the expert's terrain following took over are
    logged as 'expert' with a dive (the source rewrite keeps them); the policy's own climb
    drives the others."""
    logged, history, meta = _guarded_minute(tmp_path, world, SureClimber(), altitude_ceiling_m=3.0)
    capped = [i for i, m in enumerate(logged) if m.source == "expert"]
    assert capped, "a climber passes 3 m within a minute"
    assert all(logged[i].pitch_class < 0 for i in capped)
    others = [i for i in range(len(logged)) if i not in capped]
    assert all(logged[i].source == history[i].source for i in others)
    assert all(logged[i].pitch_class == 2 for i in others)
    assert meta["nav2goal.run"]["altitude_ceiling_m"] == "3.0"


def test_labelled_runs_log_what_ran_and_the_expert_labels_every_frame(
    tmp_path: Path, world: object
) -> None:
    """``label``: the log keeps the diver's executed actions; beside it the expert's label of
    every frame (at the frame's stamp), climbing where the diver meets the reef; the same run
    gives the same labels. Through ingest, odometry and relabel the labels become the samples'
    actions (``label_source`` 'label') and the executed ones stay the ``action_source``."""
    import polars as pl
    from mcap_ros2.reader import read_ros2_messages

    from pipelines import sim
    from pipelines.closedloop.experiment import ExperimentConfig, _process, _stages
    from storage import Lake

    cfg = CollectConfig(seed=3, minutes=0.5, n_logs=1, explore=False, label=True)
    small = SMALL.model_copy(update={"render_down": True})
    (path,) = simulate_exploration_logs(tmp_path, SureDiver(), config=cfg, sim_config=small,
                                        world=world)  # fmt: skip
    labels = pl.read_parquet(sim.label_path(path))
    acts = list(read_ros2_messages(str(path), topics=["/cmd/action"]))
    fronts = [
        m.log_time_ns for m in read_ros2_messages(str(path), topics=["/front/image/compressed"])
    ]
    assert labels.height == len(acts) == 30 * 6
    assert labels["t_ns"].to_list() == [m.log_time_ns for m in acts] == fronts
    assert {m.ros_msg.pitch_class for m in acts} == {-2}  # what ran: the diver
    assert labels["pitch_class"].max() > 0  # the expert climbs where the diver dives
    (again,) = simulate_exploration_logs(tmp_path / "b", SureDiver(), config=cfg,
                                         sim_config=small, world=world)  # fmt: skip
    assert pl.read_parquet(sim.label_path(again)).equals(labels)
    with pytest.raises(ValueError, match="needs a policy"):
        sim.simulate_log(tmp_path / "c", seed=3, minutes=0.1, label=True, world=world)

    lake = tmp_path / "lake"
    _process(
        _stages(), [path], lake, ExperimentConfig.quick(3), labels={path: sim.label_path(path)}
    )
    samples = Lake(lake).read("samples").sort("t_ns")
    assert samples.height > 0.9 * labels.height
    assert set(samples["label_source"]) == {"label"} and set(samples["action_source"]) == {"policy"}
    joined = samples.join(labels, on="t_ns", suffix="_label")
    assert joined.height == samples.height
    assert (joined["pitch_class"] == joined["pitch_class_label"]).all()
    assert (joined["yaw_class"] == joined["yaw_class_label"]).all()


def test_mean_action_drives_with_the_rounded_expected_class(tmp_path: Path, world: object) -> None:
    """``action='mean'``: the run executes the rounded expected class of each step's
    distributions (after the exploration's mixing), not a draw from them."""
    from mcap_ros2.reader import read_ros2_messages

    class Leaning:
        """Yaw spread over -1..+3 (expected +1), pitch over -1..+1 (expected 0)."""

        def predict(
            self, image: np.ndarray, goal: np.ndarray | None
        ) -> tuple[np.ndarray, np.ndarray]:
            return np.array([0, 0, 0.2, 0.2, 0.2, 0.2, 0.2]), np.array([0, 0, 1, 1, 1, 0, 0]) / 3

    small = SMALL.model_copy(update={"render_down": False})
    logged = {}
    for action in ("mean", "sample"):
        cfg = CollectConfig(seed=3, minutes=0.1, n_logs=1, explore=False, action=action)
        (path,) = simulate_exploration_logs(tmp_path / action, Leaning(), config=cfg,
                                            sim_config=small, world=world)  # fmt: skip
        logged[action] = [m.ros_msg for m in read_ros2_messages(str(path), topics=["/cmd/action"])]
    assert {(m.yaw_class, m.pitch_class) for m in logged["mean"]} == {(1, 0)}
    assert len({m.yaw_class for m in logged["sample"]}) > 2  # draws spread over the classes
