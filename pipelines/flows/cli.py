"""``nav2goal run | serve | server | flow <stage> | ci-check``: the Prefect flows."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["register", "print_report"]

console = Console()
err = Console(stderr=True)


def _fail(msg: str) -> None:
    err.print(f"[red]error:[/red] {msg}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def _prefect_env(api: str | None) -> None:
    from pipelines.flows import _env

    _env.apply_prefect_defaults()
    if api:
        os.environ["PREFECT_API_URL"] = api


def _config(path: Path | None, preset: str) -> dict[str, Any]:
    from pipelines.flows.config import load_pipeline_config

    cfg = load_pipeline_config(path, preset=preset)
    return cfg.model_dump(exclude={"preset"})


def print_report(report: Any) -> None:
    """A rich table of a :class:`FlowReport`'s outcomes."""
    t = Table(title=f"{report.flow}: {report.lake}")
    for c in ("stage", "item", "state", "work", "detail"):
        t.add_column(c)
    for o in report.outcomes:
        detail = o.message or (o.result.status if o.result else "")
        colour = "red" if not o.ok else ("green" if o.did_work else "dim")
        t.add_row(o.stage, o.item, f"[{colour}]{o.state}[/{colour}]",
                  "yes" if o.did_work else "no", detail[:120])  # fmt: skip
    console.print(t)
    for n in report.notes:
        console.print(f"  {n}")


_Inbox = Annotated[Path, typer.Option(help="folder where logs are dropped")]
_Lake = Annotated[str, typer.Option(help="lake root folder or fsspec URI")]
_State = Annotated[
    Path | None, typer.Option(help="Prefect results/caches folder (default per lake)")
]
_Preset = Annotated[str, typer.Option(help="training preset: tiny | demo | paper")]
_Runner = Annotated[
    str, typer.Option(help="per-log task runner: threads | sequential | dask | tcp://scheduler")
]
_Cfg = Annotated[Path | None, typer.Option("--config", help="TOML of per-stage overrides")]
_Until = Annotated[str, typer.Option(help="last stage: ingest|odometry|relabel|train|evaluate")]
_Api = Annotated[
    str | None, typer.Option(help="Prefect API URL (default: $PREFECT_API_URL or ephemeral)")
]


def run(
    inbox: _Inbox,
    lake: _Lake,
    preset: _Preset = "demo",
    state: _State = None,
    runner: _Runner = "threads",
    config: _Cfg = None,
    until: _Until = "evaluate",
    api: _Api = None,
) -> None:
    """Every new log in the inbox through every stage, then train and evaluate what changed."""
    _prefect_env(api)
    from pipelines.flows.errors import FlowError
    from pipelines.flows.pipeline import run_pipeline

    try:
        rep = run_pipeline(inbox, lake, state_dir=state, preset=preset,
                           config=_config(config, preset), runner=runner, until=until)  # fmt: skip
    except FlowError as e:
        _fail(str(e))
    print_report(rep)
    if rep.failed:
        _fail(f"{len(rep.failed)} task(s) failed: " + "; ".join(o.message for o in rep.failed))


def serve(
    inbox: _Inbox,
    lake: _Lake,
    every: Annotated[str, typer.Option(help="interval: 30s, 15m, 2h, ...")] = "15m",
    preset: _Preset = "demo",
    state: _State = None,
    runner: _Runner = "threads",
    config: _Cfg = None,
    until: _Until = "evaluate",
    api: _Api = None,
    name: Annotated[str, typer.Option(help="deployment name")] = "nav2goal",
) -> None:
    """Serve the end-to-end flow on a schedule (needs a server: `nav2goal server`)."""
    from pipelines.flows.errors import FlowError
    from pipelines.flows.serving import (
        DEFAULT_API_URL,
        parse_interval,
        serve_pipeline,
        wait_healthy,
    )

    url = api or os.environ.get("PREFECT_API_URL") or DEFAULT_API_URL
    _prefect_env(url)
    try:
        interval = parse_interval(every)
        if not inbox.is_dir():
            raise FlowError(f"--inbox {inbox}: no such folder")
        wait_healthy(url, timeout_s=5)
        cfg = _config(config, preset)
    except FlowError as e:
        _fail(f"{e} (start one with `nav2goal server`)" if "health" in str(e) else str(e))
    console.print(f"serving nav2goal-pipeline every {interval} against {url} (Ctrl-C stops)")
    serve_pipeline(inbox=str(inbox), lake=lake, every=interval,
                   state_dir=str(state) if state else None, preset=preset, config=cfg,
                   runner=runner, until=until, name=name)  # fmt: skip


def server(
    state: Annotated[Path, typer.Option(help="folder of the server's SQLite database")] = Path(
        ".nav2goal"
    ),
    host: Annotated[str, typer.Option(help="address to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="port (UI at http://HOST:PORT)")] = 4200,
) -> None:
    """Start the embedded Prefect server (SQLite under STATE/prefect) with its UI."""
    import subprocess

    from pipelines.flows.serving import server_command, server_env

    env = server_env(state.resolve(), port, host)
    console.print(
        f"Prefect UI: http://{host}:{port}  (export PREFECT_API_URL={env['PREFECT_API_URL']})"
    )
    try:
        rc = subprocess.call(server_command(host, port), env=env)
    except KeyboardInterrupt:
        rc = 0
    raise typer.Exit(code=rc)


flow_app = typer.Typer(help="Run one stage's Prefect flow.", no_args_is_help=True)


@flow_app.command("ingest")
def flow_ingest(inbox: _Inbox, lake: _Lake, state: _State = None, runner: _Runner = "threads",
                config: _Cfg = None, api: _Api = None) -> None:  # fmt: skip
    """Ingest every log of a folder (one cached task per log)."""
    _prefect_env(api)
    from pipelines.flows.ingest import ingest_flow

    _finish(lambda: ingest_flow(str(inbox), lake, str(state) if state else None,
                                _config(config, "demo"), runner))  # fmt: skip


@flow_app.command("odometry")
def flow_odometry(lake: _Lake, state: _State = None, runner: _Runner = "threads",
                  config: _Cfg = None, api: _Api = None) -> None:  # fmt: skip
    """Smooth every ingested log (one cached task per log)."""
    _prefect_env(api)
    from pipelines.flows.odometry import odometry_flow

    _finish(lambda: odometry_flow(lake, None, str(state) if state else None,
                                  _config(config, "demo"), runner))  # fmt: skip


@flow_app.command("relabel")
def flow_relabel(lake: _Lake, state: _State = None, config: _Cfg = None, api: _Api = None) -> None:
    """Relabel every smoothed log (one cached task)."""
    _prefect_env(api)
    from pipelines.flows.relabel import relabel_flow

    _finish(lambda: relabel_flow(lake, str(state) if state else None, _config(config, "demo")))


@flow_app.command("train")
def flow_train(lake: _Lake, out: Annotated[Path, typer.Option(help="runs folder")],
               preset: _Preset = "demo", state: _State = None, config: _Cfg = None,
               api: _Api = None) -> None:  # fmt: skip
    """Train on the lake's relabelled data (one cached task)."""
    _prefect_env(api)
    from pipelines.flows.train import train_flow

    _finish(lambda: train_flow(lake, str(out), str(state) if state else None, preset,
                               _config(config, preset)))  # fmt: skip


@flow_app.command("evaluate")
def flow_evaluate(lake: _Lake, run_dir: Annotated[Path, typer.Option(help="a training run")],
                  state: _State = None, api: _Api = None) -> None:  # fmt: skip
    """Evaluate one training run (one cached task)."""
    _prefect_env(api)
    from pipelines.flows.train import evaluate_flow

    _finish(lambda: evaluate_flow(lake, str(run_dir), str(state) if state else None))


def _finish(call: Any) -> None:
    from pipelines.flows.errors import FlowError

    try:
        rep = call()
    except FlowError as e:
        _fail(str(e))
    print_report(rep)
    if rep.failed:
        _fail(f"{len(rep.failed)} task(s) failed")


def ci_check(
    lake: _Lake,
    min_logs: Annotated[int, typer.Option(help="logs the lake must hold")] = 1,
) -> None:
    """Check a lake the end-to-end flow produced (tables present, counts consistent)."""
    from pipelines.flows.ci_check import check_lake

    problems, facts = check_lake(lake, min_logs=min_logs)
    for f in facts:
        console.print(f"  {f}")
    if problems:
        _fail("; ".join(problems))
    console.print("[green]lake OK[/green]")


def register(app: typer.Typer) -> None:
    """Add the flow commands to the main app."""
    app.command("run")(run)
    app.command("serve")(serve)
    app.command("server")(server)
    app.command("ci-check")(ci_check)
    app.add_typer(flow_app, name="flow")
    from pipelines.demo import demo

    app.command("demo")(demo)
