"""``nav2goal simulate-logs``: swim sample runs in the reef simulator and write MCAP logs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["register"]

console = Console()


def simulate_logs(
    out: Annotated[Path, typer.Option(help="folder for the MCAP logs")],
    seed: Annotated[int, typer.Option(help="world seed (and run seed)")] = 0,
    minutes: Annotated[float, typer.Option(help="simulated minutes per log")] = 1.0,
    world: Annotated[str, typer.Option(help="preset: calm, surge, murky, sandy")] = "calm",
    policy: Annotated[
        str, typer.Option(help="who drives: expert, or a training run directory (bc policy)")
    ] = "expert",
    explore: Annotated[
        bool, typer.Option(help="with --policy RUN: the paper's uncertainty-guided exploration")
    ] = False,
    n_logs: Annotated[int, typer.Option(help="runs in the same world (run index 0..N-1)")] = 1,
    fence: Annotated[
        float | None,
        typer.Option(
            help="with --policy RUN: closer than this to the world's edge (m) the expert's "
            "turn-back rule steers (logged as source 'expert'); default: no fence"
        ),
    ] = None,
    shield: Annotated[
        bool,
        typer.Option(
            help="with --policy RUN: where terrain ahead is too steep to climb in time the "
            "expert's avoidance turn steers (logged as source 'expert')"
        ),
    ] = False,
    ceiling: Annotated[
        float | None,
        typer.Option(
            help="with --policy RUN: higher than this above the terrain below (m) the "
            "expert's terrain following steers the pitch (logged as source 'expert')"
        ),
    ] = None,
    preview: Annotated[bool, typer.Option(help="also write a PNG contact sheet per log")] = False,
) -> None:
    """Swim runs in a seeded reef and write one ROS 2 MCAP log per run."""
    from pipelines.sim.config import PRESETS
    from pipelines.sim.errors import SimError
    from pipelines.sim.logwriter import log_name, swim
    from pipelines.sim.preview import write_preview
    from pipelines.sim.world import World

    if world not in PRESETS:
        console.print(f"[red]error:[/red] unknown --world {world!r}; one of {', '.join(PRESETS)}")
        raise typer.Exit(2)
    if policy != "expert" and not Path(policy).is_dir():
        console.print(
            f"[red]error:[/red] --policy {policy!r} is neither 'expert' nor a run directory"
        )
        raise typer.Exit(2)
    if explore and policy == "expert":
        console.print("[red]error:[/red] --explore needs --policy RUN_DIR (a trained policy)")
        raise typer.Exit(2)
    if fence is not None and (policy == "expert" or fence <= 0):
        console.print("[red]error:[/red] --fence needs --policy RUN_DIR and a margin > 0 m")
        raise typer.Exit(2)
    if shield and policy == "expert":
        console.print(
            "[red]error:[/red] --shield needs --policy RUN_DIR (the expert avoids anyway)"
        )
        raise typer.Exit(2)
    if ceiling is not None and (policy == "expert" or ceiling <= 0):
        console.print("[red]error:[/red] --ceiling needs --policy RUN_DIR and a height > 0 m")
        raise typer.Exit(2)
    if minutes <= 0 or n_logs < 1 or seed < 0:
        console.print("[red]error:[/red] --minutes must be > 0, --n-logs >= 1, --seed >= 0")
        raise typer.Exit(2)
    if policy != "expert":
        _simulate_policy_logs(
            out, Path(policy), seed, minutes, world, n_logs, explore, fence, shield, ceiling
        )
        return
    try:
        w = World.from_preset(world, seed)
        table = Table("log", "minutes", "messages", "MB", "collisions", "coral under")
        for i in range(n_logs):
            path = out / log_name(world, seed, i)
            run = swim(
                w,
                seed=seed,
                seconds=minutes * 60,
                run_index=i,
                out=path,
                n_previews=4 if preview else 0,
            )
            if preview:
                write_preview(path.with_suffix(".png"), w, run)
            table.add_row(
                str(path),
                f"{minutes:g}",
                str(run.n_messages),
                f"{path.stat().st_size / 1e6:.1f}",
                str(run.collisions),
                f"{run.coral_under:.0%}",
            )
    except (SimError, OSError) as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(1) from None
    console.print(table)


def _simulate_policy_logs(
    out: Path,
    run: Path,
    seed: int,
    minutes: float,
    world: str,
    n_logs: int,
    explore: bool,
    fence: float | None = None,
    shield: bool = False,
    ceiling: float | None = None,
) -> None:
    """A trained policy drives (with exploration: the paper's phase-2 collection; each logged
    action's source is 'exploration' where the exploration action was taken, else 'policy')."""
    from pipelines.closedloop.collect import CollectConfig, simulate_exploration_logs
    from pipelines.closedloop.errors import ClosedLoopError
    from pipelines.sim.errors import SimError

    try:
        cfg = CollectConfig(
            seed=seed, minutes=minutes, n_logs=n_logs, world=world, explore=explore,
            fence_margin_m=fence, obstacle_shield=shield, altitude_ceiling_m=ceiling,
        )  # fmt: skip
        paths = simulate_exploration_logs(out, run, config=cfg)
    except (ClosedLoopError, SimError, OSError) as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(1) from None
    table = Table("log", "minutes", "MB", "driver")
    for p in paths:
        drv = f"{run.name} + exploration" if explore else run.name
        table.add_row(str(p), f"{minutes:g}", f"{p.stat().st_size / 1e6:.1f}", drv)
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add the simulator's commands to the main app."""
    app.command("simulate-logs")(simulate_logs)
