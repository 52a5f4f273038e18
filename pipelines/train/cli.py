"""`nav2goal train`, `nav2goal evaluate` and `nav2goal export`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

__all__ = ["register", "train_main"]

console = Console()


def _fail(e: Exception) -> None:
    console.print(f"[red]error:[/red] {e}", soft_wrap=True)
    raise typer.Exit(1)


def _train(
    lake: Path,
    out: Path,
    preset_name: str | None,
    config: Path | None,
    model: str | None,
    seed: int | None,
    progress: bool,
    init_from: Path | None = None,
    freeze_backbone: bool = False,
) -> None:
    from pipelines.relabel.errors import RelabelError
    from pipelines.train.config import load_config
    from pipelines.train.errors import TrainError
    from pipelines.train.run import run_train

    try:
        cfg = load_config(config, preset_name=preset_name or "tiny")
        over: dict[str, object] = {}
        if model is not None:
            over["model"] = {"kind": model}
        if seed is not None:
            over["seed"] = seed
        if init_from is not None or freeze_backbone:
            init: dict[str, object] = {"freeze_backbone": freeze_backbone}
            if init_from is not None:
                init["run"] = str(init_from)
            over["init"] = init
        if over:
            cfg = cfg.with_overrides(**over)
        s = run_train(lake, out_dir=out, config=cfg, progress=progress)
    except (TrainError, RelabelError) as e:
        _fail(e)
        return
    if int(os.environ.get("RANK", "0")) != 0:
        return  # under torchrun only rank 0 reports
    console.print(
        f"[bold]{s.run_id}[/bold] ({s.kind}) -> {s.run_dir}\n"
        f"  {s.n_train} train / {s.n_val} val samples, {s.epochs_done} epochs, {s.steps} steps, "
        f"{s.images_per_s:.0f} img/s x {s.world_size} process(es)\n"
        + (
            f"  model: epoch {s.selected_epoch + 1} (optim.select)"
            + (" (stopped early: optim.patience)" if s.stopped_early else "")
            + "\n"
            if s.selected_epoch >= 0
            else ""
        )
        + f"  val accuracy yaw {s.val_acc_yaw:.3f}, pitch {s.val_acc_pitch:.3f}"
        + (f"\n  weights sha256 {s.weights_sha256[:16]}" if s.weights_sha256 else "")
    )


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        lake: Annotated[Path, typer.Option(help="lake root folder")],
        out: Annotated[Path, typer.Option(help="folder of run directories")] = Path("runs"),
        preset: Annotated[
            str | None, typer.Option(help="tiny | demo | paper (default tiny)")
        ] = None,
        config: Annotated[Path | None, typer.Option(help="TOML file over the preset")] = None,
        model: Annotated[str | None, typer.Option(help="bc | gc")] = None,
        seed: Annotated[int | None, typer.Option(help="run seed")] = None,
        progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
        init_from: Annotated[
            Path | None,
            typer.Option(help="run directory whose weights start this run (a bc for a gc)"),
        ] = None,
        freeze_backbone: Annotated[
            bool, typer.Option(help="hold the started backbone fixed (needs --init-from)")
        ] = False,
    ) -> None:
        """Train a behaviour-cloning or goal-conditioned policy (one run directory)."""
        if model not in (None, "bc", "gc"):
            _fail(ValueError(f"--model must be bc or gc, got {model!r}"))
        _train(lake, out, preset, config, model, seed, progress, init_from, freeze_backbone)

    @app.command("evaluate")
    def evaluate(
        run: Annotated[Path, typer.Option(help="run directory")],
        lake: Annotated[Path | None, typer.Option(help="lake (default: the run's)")] = None,
    ) -> None:
        """Offline evaluation of a run: accuracy, confusion, ECE of MC predictions."""
        from pipelines.train.errors import TrainError
        from pipelines.train.evaluate import evaluate_run

        try:
            s = evaluate_run(run, lake_root=lake)
        except TrainError as e:
            _fail(e)
            return
        console.print(
            f"[bold]{s.run_id}[/bold]: {s.n_val} val items; accuracy yaw {s.acc_yaw:.3f} "
            f"pitch {s.acc_pitch:.3f}; ECE yaw {s.ece_yaw:.3f} pitch {s.ece_pitch:.3f}"
            + ("" if s.data_matches else "\n  [yellow]lake data differ from training's[/yellow]")
            + f"\n  wrote {s.run_dir / 'eval.json'} and {s.run_dir / 'plots'}"
        )

    @app.command("export")
    def export(
        run: Annotated[Path, typer.Option(help="run directory")],
        onnx: Annotated[bool, typer.Option(help="also export ONNX")] = True,
    ) -> None:
        """Export a run's policy to TorchScript (and ONNX), checked against eager."""
        from pipelines.train.errors import TrainError
        from pipelines.train.export import export_run

        try:
            reports = export_run(run, onnx=onnx)
        except TrainError as e:
            _fail(e)
            return
        for r in reports:
            console.print(f"{r.path}: max |diff| {r.max_abs_diff:.1e} ({r.checked})")


def train_main() -> None:
    """Entry point for ``torchrun -m pipelines.train``: the train command alone."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(app)
    app(["train", *__import__("sys").argv[1:]])
