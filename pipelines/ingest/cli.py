"""`nav2goal ingest LOG... --lake DIR [--topics MAP.toml]`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["register"]

_TABLES = (
    "imu",
    "depth",
    "sonar",
    "mag",
    "frames",
    "cameras",
    "actions",
    "onboard_odom",
    "ground_truth",
)


def register(app: typer.Typer) -> None:
    @app.command()
    def ingest(
        logs: Annotated[list[Path], typer.Argument(help="MCAP files, ROS 1 bags, rosbag2 folders")],
        lake: Annotated[Path, typer.Option(help="lake root folder")] = Path("lake"),
        topics: Annotated[
            Path | None, typer.Option(help="topic map TOML: which topic is which sensor")
        ] = None,
        progress: Annotated[bool, typer.Option(help="show a progress bar (on a terminal)")] = True,
        force: Annotated[bool, typer.Option(help="re-ingest logs already in the lake")] = False,
        keep_going: Annotated[bool, typer.Option(help="go on after a log fails")] = False,
        verbose: Annotated[bool, typer.Option("-v", help="print every warning")] = False,
    ) -> None:
        """Ingest robot logs into the lake's contract tables (one transaction per log)."""
        from pipelines.ingest import IngestConfig, IngestError, ingest_logs

        console = Console()
        try:
            results = ingest_logs(
                logs,
                lake,
                topic_map=topics,
                config=IngestConfig(force=force),
                progress=progress,
                keep_going=keep_going,
            )
        except IngestError as e:
            Console(stderr=True).print(
                f"[red]ingest failed:[/red] {e}", highlight=False, soft_wrap=True
            )
            raise typer.Exit(1) from None
        table = Table(title=f"ingested into {lake}")
        for col in ("log", "log_id", "status", "messages", "rows written", "warnings"):
            table.add_column(
                col,
                justify="right" if col in ("messages", "warnings") else "left",
                no_wrap=col == "log_id",
            )
        for r in results:
            rows = ", ".join(f"{t} {r.rows[t]:,}" for t in _TABLES if t in r.rows) or "-"
            table.add_row(
                Path(r.source).name,
                r.log_id or "-",
                r.status + (" (already in lake)" if r.skipped else ""),
                f"{r.n_messages:,}",
                rows,
                str(len(r.warnings)),
            )
        console.print(table)
        for r in results:
            if r.error:
                console.print(f"[red]{r.source}[/red]: {r.error}", highlight=False)
            shown = r.warnings if verbose else r.warnings[:5]
            for w in shown:
                console.print(f"  [yellow]{Path(r.source).name}[/yellow]: {w}", highlight=False)
            if len(r.warnings) > len(shown):
                console.print(f"  ... {len(r.warnings) - len(shown)} more (-v shows all)")
        if any(r.status == "failed" for r in results):
            raise typer.Exit(1)
