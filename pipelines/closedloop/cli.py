"""``nav2goal closed-loop``, ``nav2goal explore-logs`` and ``nav2goal experiment paper|compare``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["register"]

console = Console()
err = Console(stderr=True)


def _fail(msg: str) -> None:
    err.print(f"[red]error:[/red] {msg}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def _errors() -> tuple[type[BaseException], ...]:
    from pipelines.closedloop.errors import ClosedLoopError
    from storage import LakeError

    return (ClosedLoopError, LakeError)


def print_aggregate(title: str, agg: dict[str, Any]) -> None:
    """A rich table of an aggregate: rates with Wilson, means with bootstrap intervals."""
    t = Table(title=title)
    for c in ("measure", "value", "95% interval"):
        t.add_column(c)
    for k in ("reached", "collisions", "waypoints_reached", "time_s", "path_m", "coral_visible"):
        e = agg[k]
        t.add_row(k, f"{e['value']:.3g}", f"[{e['lo']:.3g}, {e['hi']:.3g}]")
    t.add_row("episodes", str(agg["n"]), "")
    t.add_row("out_of_support", str(agg["out_of_support"]), "")
    t.add_row("end reasons", ", ".join(f"{k} {v}" for k, v in agg["end_reasons"].items()), "")
    console.print(t)


def closed_loop(
    lake: Annotated[Path, typer.Option(help="lake root folder")],
    policy: Annotated[str, typer.Option(help="direct | bc | gc")],
    run: Annotated[
        list[Path] | None,
        typer.Option(help="training run directory (bc, gc); repeat it for an ensemble"),
    ] = None,
    trials: Annotated[int, typer.Option(help="episodes")] = 30,
    seed: Annotated[int, typer.Option(help="seed of missions and episodes")] = 0,
    env: Annotated[str, typer.Option(help="reef | replay")] = "reef",
    missions: Annotated[
        bool, typer.Option("--missions", help="waypoint missions instead of start/goal pairs")
    ] = False,
    mission_kind: Annotated[
        str, typer.Option(help="with --missions: spliced | random")
    ] = "spliced",
    waypoints: Annotated[int, typer.Option(help="waypoints per mission")] = 10,
    goal_min: Annotated[float, typer.Option(help="start/goal pairs: shortest range, m")] = 15.0,
    goal_max: Annotated[float, typer.Option(help="start/goal pairs: longest range, m")] = 30.0,
    world: Annotated[str, typer.Option(help="Reef preset when the lake names none")] = "calm",
    world_seed: Annotated[
        int | None, typer.Option(help="Reef world seed (default: lake's)")
    ] = None,
    pose_source: Annotated[
        str, typer.Option(help="Replay poses: samples | ground_truth")
    ] = "samples",
    json_out: Annotated[
        Path | None, typer.Option("--json", help="also write the JSON here")
    ] = None,
    goal_clip: Annotated[
        float | None, typer.Option(help="gc: show the policy the goal at most this far, m")
    ] = None,
    goal_floor: Annotated[
        float | None, typer.Option(help="gc: show the policy a nearer goal this far, m")
    ] = None,
    action: Annotated[
        str,
        typer.Option(help="class from the policy's distributions: mean | mode | argmax | sample"),
    ] = "mean",
    behaviour: Annotated[
        Path | None,
        typer.Option(
            help="gc: a bc run whose distributions, to --behaviour-weight, multiply the gc's"
        ),
    ] = None,
    behaviour_weight: Annotated[float, typer.Option(help="gc: exponent of the bc's")] = 1.0,
    behaviour_heads: Annotated[
        str, typer.Option(help="gc: the outputs combined with the bc's: yaw,pitch | yaw | pitch")
    ] = "yaw,pitch",
) -> None:
    """Drive a policy through missions; one `closed_loop` row per episode and a JSON file."""
    from pipelines.closedloop.config import ClosedLoopConfig, validated
    from pipelines.closedloop.evaluate import run_closed_loop

    if not lake.is_dir():
        _fail(f"--lake {lake}: no such folder")
    try:
        cfg = validated(
            ClosedLoopConfig,
            {
                "trials": trials, "seed": seed, "env": env, "world": world,
                "world_seed": world_seed,
                "missions": (mission_kind if missions else "goal"),
                "mission": {"n_waypoints": waypoints, "goal_range_m": (goal_min, goal_max)},
                "replay": {"pose_source": pose_source}, "goal_clip_m": goal_clip,
                "goal_floor_m": goal_floor, "episode": {"action": action},
                "behaviour_run": None if behaviour is None else str(behaviour),
                "behaviour_weight": behaviour_weight,
                "behaviour_heads": [h.strip() for h in behaviour_heads.split(",") if h.strip()],
            },
            "closed-loop options",
        )  # fmt: skip
        s = run_closed_loop(
            lake, policy=policy, run_dir=run or None, config=cfg, json_path=json_out
        )
    except _errors() as e:
        _fail(str(e))
    print_aggregate(f"{s.policy} in {s.env}, {s.missions} missions, seed {seed}", s.aggregate)
    console.print(
        f"wrote closed_loop/eval_id={s.eval_id} ({s.n_episodes} rows) and _meta/{s.json_meta}.json"
        + (f" and {json_out}" if json_out else "")
        + f" in {s.seconds:.1f} s"
    )


def explore_logs(
    policy: Annotated[Path, typer.Option(help="training run directory of the behaviour policy")],
    out: Annotated[Path, typer.Option(help="folder for the MCAP logs")],
    seed: Annotated[int, typer.Option(help="seed of the runs and of exploration")] = 0,
    minutes: Annotated[float, typer.Option(help="minutes per log")] = 5.0,
    logs: Annotated[int, typer.Option(help="number of logs")] = 1,
    world: Annotated[str, typer.Option(help="simulator preset")] = "calm",
    explore: Annotated[bool, typer.Option(help="uncertainty-guided exploration")] = True,
    fence: Annotated[
        float | None,
        typer.Option(help="turn back closer than this to the world's edge (m); default: none"),
    ] = None,
    shield: Annotated[
        bool,
        typer.Option(help="the expert turns away from terrain too steep to climb in time"),
    ] = False,
    ceiling: Annotated[
        float | None,
        typer.Option(help="the expert dives back higher than this above the reef (m)"),
    ] = None,
) -> None:
    """Swim a trained policy with exploration in the simulator and write MCAP logs."""
    from pipelines.closedloop.collect import CollectConfig, simulate_exploration_logs
    from pipelines.closedloop.config import validated

    try:
        cfg = validated(
            CollectConfig,
            {
                "seed": seed,
                "minutes": minutes,
                "n_logs": logs,
                "world": world,
                "explore": explore,
                "fence_margin_m": fence,
                "obstacle_shield": shield,
                "altitude_ceiling_m": ceiling,
            },
            "explore-logs options",
        )
        paths = simulate_exploration_logs(out, policy, config=cfg)
    except _errors() as e:
        _fail(str(e))
    for p in paths:
        console.print(f"wrote {p}")


experiment_app = typer.Typer(help="The paper's experiments.", no_args_is_help=True)


@experiment_app.command("paper")
def experiment_paper(
    lake: Annotated[Path, typer.Option(help="lake root folder (created)")],
    out: Annotated[Path | None, typer.Option(help="folder for logs, runs, plots")] = None,
    seed: Annotated[int, typer.Option(help="seed of everything")] = 0,
    quick: Annotated[bool, typer.Option(help="toy scale (minutes), for tests")] = False,
    scale: Annotated[
        str,
        typer.Option(
            help="quick (minutes) | medium (~30 min on 2 cores) | large (~40 min) | paper (hours)"
        ),
    ] = "paper",
    overrides: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="FIELD=VALUE (JSON) over the scale's config, e.g. gc_tau=120; repeatable",
        ),
    ] = None,
) -> None:
    """Phase 1 expert + BC, phase 2 exploration logs + relabel, phase 3 gc + evaluation.
    Phases whose data and training config are unchanged are reused from ``OUT/cache``."""
    from pipelines.closedloop.experiment import ExperimentConfig, run_experiment

    try:
        cfg = ExperimentConfig.scale("quick" if quick else scale, seed)
        cfg = cfg.with_overrides(overrides or [])
        s = run_experiment(lake, out_dir=out, config=cfg, log=console.print)
    except _errors() as e:
        _fail(str(e))
    for name, agg in s.aggregates.items():
        print_aggregate(name, agg)
    for k, v in s.comparison.items():
        console.print(f"{k}: {v['value']:.3g} [{v['lo']:.3g}, {v['hi']:.3g}]")
    console.print(f"report {s.report}; plots {', '.join(str(p) for p in s.plots)}")


@experiment_app.command("compare")
def experiment_compare(
    a: Annotated[Path, typer.Argument(help="a build's report.json (or its out folder)")],
    b: Annotated[Path, typer.Argument(help="another build's report.json (or its out folder)")],
) -> None:
    """Line up two builds of an experiment: the environment, each training's tables, weights
    and code, and the headline figures; names the first item where they part."""
    from pipelines.closedloop.lineage import compare_reports, read_report

    try:
        rows = compare_reports(read_report(a), read_report(b))
    except _errors() as e:
        _fail(str(e))
    t = Table(title=f"{a} vs {b}")
    for c in ("item", "A", "B", ""):
        t.add_column(c)
    for r in rows:
        style = None if r.same else "bold red"
        t.add_row(r.item, r.a, r.b, "same" if r.same else "differs", style=style)
    console.print(t)
    first = next((r for r in rows if not r.same), None)
    if first is None:
        console.print("the two builds agree on every recorded item")
    else:
        console.print(f"first difference: {first.item}")


def register(app: typer.Typer) -> None:
    """Add ``closed-loop``, ``explore-logs`` and ``experiment`` to the main app."""
    app.command("closed-loop")(closed_loop)
    app.command("explore-logs")(explore_logs)
    app.add_typer(experiment_app, name="experiment")
