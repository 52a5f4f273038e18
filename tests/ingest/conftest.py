"""Fixtures: real tiny logs written with the mcap and rosbags writers (session-scoped)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import logs as _logs  # noqa: E402


@pytest.fixture(scope="session")
def sample() -> _logs.SampleLog:
    return _logs.sample_messages()


@pytest.fixture(scope="session")
def mcap_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("mcap")


@pytest.fixture(scope="session")
def sample_mcap(sample: _logs.SampleLog, mcap_dir: Path) -> Path:
    meta = {"nav2goal.world": {"preset": "reef", "seed": "7"}}
    return _logs.write_mcap(mcap_dir / "sample.mcap", sample, metadata=meta, attachment=True)
