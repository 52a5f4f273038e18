"""Fixtures of the flow tests: one Prefect test harness per session, real tiny logs."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from pipelines.flows import _env  # noqa: F401  (Prefect defaults before Prefect is imported)

os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")


@pytest.fixture(scope="session")
def prefect_harness() -> Iterator[str]:
    """One temporary Prefect server (SQLite) for the whole session; yields its API URL."""
    from prefect.settings import PREFECT_API_URL
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield str(PREFECT_API_URL.value())


@pytest.fixture(scope="session")
def sim_inbox(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An inbox of two short simulated logs (6 s each, seeds 11 and 12): every sensor."""
    from pipelines.flows.stages import entry

    inbox = tmp_path_factory.mktemp("sim_inbox")
    simulate_log = entry("sim")
    for seed in (11, 12):
        simulate_log(inbox, seed=seed, minutes=0.1)
    return inbox
