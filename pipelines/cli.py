"""The `nav2goal` command: every stage is a sub-command.

Each stage package exposes ``register(app)`` in its ``cli`` module; this file only wires them.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from pipelines.version import PIPELINE_VERSION

__all__ = ["app", "main"]

app = typer.Typer(
    name="nav2goal",
    help="Robot logs -> smoothed trajectories -> hindsight-relabelled data -> navigation policies.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()

# Stage packages with a `cli.register(app)`, in data-flow order.
STAGES: list[str] = [
    "sim",
    "ingest",
    "odometry",
    "relabel",
    "train",
    "closedloop",
    "flows",
    "report",
]


@app.command()
def query(
    sql: Annotated[str, typer.Argument(help="SQL; every lake table is a view of the same name")],
    lake: Annotated[Path, typer.Option(help="lake root folder or URI")] = Path("lake"),
    csv: Annotated[bool, typer.Option(help="print CSV instead of a table")] = False,
) -> None:
    """Run SQL over the lake with DuckDB."""
    import polars as pl

    from storage import Lake

    df = Lake(lake).query(sql)
    if csv:
        sys.stdout.write(df.write_csv())
    else:
        with pl.Config(tbl_rows=50, tbl_cols=30, fmt_str_lengths=60):
            console.print(str(df))


@app.command()
def version() -> None:
    """Print the pipeline version."""
    console.print(PIPELINE_VERSION)


for _stage in STAGES:
    importlib.import_module(f"pipelines.{_stage}.cli").register(app)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
