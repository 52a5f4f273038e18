"""``nav2goal report``: a static HTML report of the lake with PNG plots."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

__all__ = ["register"]

console = Console()
err = Console(stderr=True)


def report(
    lake: Annotated[str, typer.Option(help="lake root folder or fsspec URI")],
    out: Annotated[Path, typer.Option(help="folder to write index.html and img/ into")] = Path(
        "report"
    ),
    max_logs: Annotated[int, typer.Option(help="newest logs shown")] = 50,
    max_runs: Annotated[int, typer.Option(help="newest runs shown")] = 20,
) -> None:
    """Write OUT/index.html: per log sensor rates, gaps, VO outages, trajectory and ATE; per
    run training curves, accuracy, calibration; closed-loop results."""
    from pipelines.report import ReportError, build_report
    from storage import LakeError

    try:
        s = build_report(lake, out, max_logs=max_logs, max_runs=max_runs)
    except (ReportError, LakeError) as e:
        err.print(f"[red]error:[/red] {e}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    console.print(f"report: {s.path} ({s.n_logs} log(s), {s.n_runs} run(s), {s.n_images} plot(s))")


def register(app: typer.Typer) -> None:
    """Add ``report`` to the main app."""
    app.command("report")(report)
