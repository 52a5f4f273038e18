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
