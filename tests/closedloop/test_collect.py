"""Phase-2 collection: an uncertain behaviour policy with exploration swims in the simulator
and writes real MCAP logs; the same seeds give the same bytes, another exploration seed not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from pipelines.closedloop.collect import CollectConfig, simulate_exploration_logs
from pipelines.closedloop.config import ExplorationConfig
from pipelines.policy import one_hot
from tests.closedloop.conftest import SMALL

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
