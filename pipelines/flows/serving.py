"""Scheduled runs and the embedded Prefect server (SQLite under a state folder).

``nav2goal server`` runs ``prefect server start`` with ``PREFECT_HOME`` in the state folder;
``nav2goal serve`` serves the end-to-end flow on an interval against it. One-off runs need no
server (Prefect's ephemeral mode).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import urllib.error
import urllib.request
from datetime import timedelta
from pathlib import Path
from typing import Any

from pipelines.flows.errors import ConfigError, FlowError

__all__ = [
    "DEFAULT_API_URL",
    "parse_interval",
    "server_command",
    "server_env",
    "wait_healthy",
    "serve_pipeline",
]

DEFAULT_API_URL = "http://127.0.0.1:4200/api"
_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}


def parse_interval(text: str) -> timedelta:
    """``90``, ``30s``, ``15m``, ``2h`` or ``1d`` as a timedelta (at least one second)."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text)
    if not m:
        raise ConfigError(f"--every {text!r}: use a number with s, m, h or d (e.g. 15m)")
    seconds = float(m.group(1)) * _UNITS[m.group(2) or "s"]
    if seconds < 1:
        raise ConfigError(f"--every {text!r}: the interval must be at least 1 s")
    return timedelta(seconds=seconds)


def server_env(state_dir: Path, port: int, host: str = "127.0.0.1") -> dict[str, str]:
    """Environment of an embedded server: ``PREFECT_HOME`` (its SQLite DB) in the state."""
    home = state_dir / "prefect"
    home.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.update(
        PREFECT_HOME=str(home),
        PREFECT_API_URL=f"http://{host}:{port}/api",
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_UI_API_URL=f"http://{host}:{port}/api",
    )
    return env


def server_command(host: str, port: int) -> list[str]:
    """The ``prefect server start`` command line of this interpreter."""
    exe = Path(sys.executable).with_name("prefect")
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "prefect"]
    return [*base, "server", "start", "--host", host, "--port", str(port)]


def wait_healthy(
    api_url: str, timeout_s: float = 90.0, proc: subprocess.Popen[Any] | None = None
) -> None:
    """Block until ``<api_url>/health`` answers, or raise :class:`FlowError`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise FlowError(
                f"Prefect server exited with code {proc.returncode} before it was ready"
            )
        try:
            with urllib.request.urlopen(f"{api_url.rstrip('/')}/health", timeout=2) as r:
                if r.status == 200:
                    return
        except (urllib.error.URLError, OSError):
            pass
        time.sleep(0.3)
    raise FlowError(f"Prefect server at {api_url} did not answer /health within {timeout_s:.0f} s")


def serve_pipeline(
    *,
    inbox: str,
    lake: str,
    every: timedelta,
    state_dir: str | None,
    preset: str,
    config: dict[str, Any] | None,
    runner: str,
    until: str = "evaluate",
    name: str = "nav2goal",
) -> None:
    """Serve the end-to-end flow on an interval (blocks; one run at a time)."""
    from pipelines.flows.pipeline import pipeline_flow

    params: dict[str, Any] = {
        "inbox": str(Path(inbox).resolve()),
        "lake": lake,
        "state_dir": state_dir,
        "preset": preset,
        "config": config,
        "runner": runner,
        "until": until,
    }
    pipeline_flow.serve(
        name=name,
        interval=every,
        parameters=params,
        limit=1,
        print_starting_message=False,
    )
