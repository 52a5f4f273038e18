"""``nav2goal demo``: simulate a few short logs, run the end-to-end flow, write the report.

Everything lands in one workspace folder (``demo/`` by default): ``inbox/`` (the simulated
logs), ``lake/``, ``state/`` (Prefect results and caches, training runs) and ``report/``. A
second run with nothing new is served from the caches.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["demo", "simulate_inbox"]

console = Console()

#: (preset, seed) of the demo's logs
_LOGS = (("calm", 1), ("calm", 2), ("surge", 3), ("sandy", 4))


def simulate_inbox(inbox: Path, *, n_logs: int, minutes: float) -> list[Path]:
    """Simulated logs in ``inbox`` (skipped where the file is there already)."""
    from pipelines.flows.stages import entry

    simulate_log = entry("sim")
    inbox.mkdir(parents=True, exist_ok=True)
    out = []
    for preset, seed in _LOGS[:n_logs]:
        existing = sorted(inbox.glob(f"sim_{preset}_s{seed}_*.mcap"))
        if existing:
            out.append(existing[0])
            continue
        out.append(Path(simulate_log(inbox, seed=seed, minutes=minutes, preset=preset)))
    return out


def demo(
    workdir: Annotated[Path, typer.Option(help="workspace folder")] = Path("demo"),
    logs: Annotated[int, typer.Option(min=1, max=len(_LOGS), help="simulated logs")] = 3,
    minutes: Annotated[float, typer.Option(help="simulated minutes per log")] = 1.5,
    preset: Annotated[str, typer.Option(help="training preset: tiny | demo | paper")] = "demo",
    runner: Annotated[
        str, typer.Option(help="task runner: threads | dask | tcp://...")
    ] = "threads",
) -> None:
    """Simulate logs, run every stage through Prefect, print a summary and the report path."""
    from pipelines.flows import _env

    _env.apply_prefect_defaults()
    from pipelines.flows.cli import print_report
    from pipelines.flows.errors import FlowError
    from pipelines.flows.pipeline import run_pipeline
    from pipelines.report import build_report

    t0 = time.perf_counter()
    inbox = workdir / "inbox"
    paths = simulate_inbox(inbox, n_logs=logs, minutes=minutes)
    t_sim = time.perf_counter() - t0
    console.print(f"{len(paths)} simulated log(s) in {inbox} ({t_sim:.0f} s)")
    try:
        rep = run_pipeline(inbox, workdir / "lake", state_dir=workdir / "state", preset=preset,
                           runner=runner)  # fmt: skip
    except FlowError as e:
        console.print(f"[red]error:[/red] {e}")
        raise typer.Exit(code=1) from None
    t_flow = time.perf_counter() - t0 - t_sim
    print_report(rep)
    summary = build_report(workdir / "lake", workdir / "report")
    table = Table(title="demo summary")
    table.add_column("what")
    table.add_column("value")
    train = next((o.result for o in rep.outcomes if o.stage == "train" and o.result), None)
    ev = next((o.result for o in rep.outcomes if o.stage == "evaluate" and o.result), None)
    rows = [
        ("logs", str(len(paths))),
        ("tasks that did work / cached / failed",
         f"{len(rep.worked)} / {sum(o.state == 'Cached' for o in rep.outcomes)} / {len(rep.failed)}"),
        ("simulation (s)", f"{t_sim:.0f}"),
        ("flow (s)", f"{t_flow:.0f}"),
    ]  # fmt: skip
    if train is not None:
        rows.append(("training run", str(train.summary.get("run_id"))))
    if ev is not None:
        s = ev.summary
        rows.append(("val accuracy yaw / pitch",
                     f"{s.get('acc_yaw', float('nan')):.3f} / {s.get('acc_pitch', float('nan')):.3f}"))  # fmt: skip
        rows.append(("ECE yaw / pitch",
                     f"{s.get('ece_yaw', float('nan')):.3f} / {s.get('ece_pitch', float('nan')):.3f}"))  # fmt: skip
    rows.append(("report", str(summary.path.resolve())))
    for r in rows:
        table.add_row(*r)
    console.print(table)
    if rep.failed:
        raise typer.Exit(code=1)
