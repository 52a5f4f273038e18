"""``nav2goal relabel``: samples, hindsight goals and splits from a lake."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

__all__ = ["register"]

console = Console()
err = Console(stderr=True)


def _fail(msg: str) -> None:
    err.print(f"[red]error:[/red] {msg}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def relabel(
    lake: Annotated[Path, typer.Option(help="lake root folder")],
    tau: Annotated[int, typer.Option(help="max goal offset in steps (control-rate frames)")],
    seed: Annotated[int, typer.Option(help="seed of goals and split")],
    k: Annotated[int, typer.Option(help="goals per sample in the goals table")] = 1,
    goal_format: Annotated[
        str, typer.Option(help="preferred goal input for training: cartesian|polar")
    ] = "cartesian",
    labels: Annotated[
        Path | None, typer.Option(help="human label file (CSV or Parquet) overriding actions")
    ] = None,
    label_heads: Annotated[
        str, typer.Option(help="the heads the labels override: yaw,pitch|yaw|pitch")
    ] = "yaw,pitch",
    split_by: Annotated[str, typer.Option(help="split unit: log|segment")] = "log",
    val_fraction: Annotated[float, typer.Option(help="share of validation units")] = 0.2,
    negative_fraction: Annotated[float, typer.Option(help="share of negative goals")] = 0.0,
    max_gap_s: Annotated[
        float, typer.Option(help="a longer gap in any stream ends a segment")
    ] = 0.5,
    max_sigma_m: Annotated[
        float, typer.Option(help="sigma_xy (m) above which a sample gets no goal")
    ] = 1.0,
    collision_cut: Annotated[
        tuple[float, float],
        typer.Option(
            help="drop the frames BEFORE s ahead of to AFTER s past each logged "
            "terrain collision (simulated logs), splitting their segment"
        ),
    ] = (0.0, 0.0),
) -> None:
    """Join front frames, actions and poses into samples; draw hindsight goals; split."""
    from pipelines.relabel.config import JoinConfig, RelabelConfig
    from pipelines.relabel.errors import RelabelError
    from pipelines.relabel.flow import run_relabel
    from storage import LakeError

    if not lake.is_dir():
        _fail(f"--lake {lake}: no such folder")
    try:
        cfg = RelabelConfig(
            tau=tau,
            seed=seed,
            k=k,
            goal_format=goal_format,
            labels=labels,
            split_by=split_by,
            val_fraction=val_fraction,
            negative_fraction=negative_fraction,
            join=JoinConfig(
                max_gap_ns=int(round(max_gap_s * 1e9)),
                max_sigma_xy_m=max_sigma_m,
                collision_cut_s=collision_cut,
                label_heads=tuple(h.strip() for h in label_heads.split(",")),
            ),
        )
    except ValidationError as e:
        first = e.errors()[0]
        field = ".".join(str(p) for p in first["loc"]) or "config"
        _fail(f"invalid option {field}: {first['msg']} (got {str(first.get('input'))!r})")
    try:
        s = run_relabel(lake, config=cfg)
    except (RelabelError, LakeError) as e:
        _fail(str(e))
    t = Table(title=f"relabel {s.lake}", show_header=True)
    for c in ("log_id", "frames", "samples", "segments", "labelled", "quality_ok", "cut"):
        t.add_column(c, justify="right" if c != "log_id" else "left")
    for r in s.reports:
        t.add_row(
            r.log_id, str(r.n_frames), str(r.n_samples), str(r.n_segments),
            str(r.n_labelled), str(r.n_quality_ok), str(r.dropped_collision),
        )  # fmt: skip
    console.print(t)
    for log_id, why in s.skipped:
        console.print(f"[yellow]skipped[/yellow] {log_id}: {why}")
    console.print(
        f"samples {s.n_samples}, goals {s.n_goals} ({s.n_negative} negative, tau {tau}, k {k}, "
        f"seed {seed}), split {s.split_id} by {split_by} (segments {s.split_counts}), "
        f"{s.seconds:.2f} s"
    )
    if s.labels_unmatched:
        console.print(f"[yellow]{s.labels_unmatched} label(s) matched no frame[/yellow]")


def register(app: typer.Typer) -> None:
    """Add ``relabel`` to the main app."""
    app.command("relabel")(relabel)
