"""`nav2goal odometry`: smooth logs of a lake (VO, sonar scale, gtsam factor graph)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.console import Console

if TYPE_CHECKING:
    from pipelines.odometry.run import LogResult

__all__ = ["register"]


def _surge_text(r: LogResult) -> str:
    """The summary's surge part (", surge 9.00 s (0.41 m/s)"), empty where none was modelled."""
    if not np.isfinite(r.surge_period_s):
        return ""
    amp = f" ({r.surge_amplitude_mps:.2f} m/s)" if np.isfinite(r.surge_amplitude_mps) else ""
    return f", surge {r.surge_period_s:.2f} s{amp}"


def register(app: typer.Typer) -> None:
    console = Console()

    @app.command()
    def odometry(
        lake: Annotated[Path, typer.Option(help="lake root folder")] = Path("lake"),
        log: Annotated[str | None, typer.Option(help="one log id (default: every log)")] = None,
        solver: Annotated[str, typer.Option(help="batch | isam2 | fixed-lag")] = "batch",
        force_vo: Annotated[bool, typer.Option(help="recompute VO even if stored")] = False,
        bundle_window: Annotated[
            int,
            typer.Option(
                help="opt-in: re-solve each VO pair in a bundle adjustment over this many "
                "keyframes (>= 3; recomputes VO; 0: off, the default)"
            ),
        ] = 0,
    ) -> None:
        """Recompute smoothed poses: write tables vo and poses."""
        from pydantic import ValidationError

        from pipelines.odometry.config import OdometryConfig, VOConfig
        from pipelines.odometry.errors import OdometryError
        from pipelines.odometry.run import run_odometry

        try:
            vo_cfg = VOConfig(force=force_vo or bundle_window >= 3, bundle_window=bundle_window)
            cfg = OdometryConfig(solver=solver, vo=vo_cfg)
            summary = run_odometry(lake, log_id=log, config=cfg)
        except ValidationError as e:  # name the field, not only the model
            what = "; ".join(f"{'.'.join(map(str, x['loc']))}: {x['msg']}" for x in e.errors())
            console.print(f"[red]error:[/red] {e.title}: {what}")
            raise typer.Exit(1) from None
        except OdometryError as e:
            console.print(f"[red]error:[/red] {str(e).splitlines()[0]}")
            raise typer.Exit(1) from None
        for r in summary.logs:
            console.print(
                f"{r.log_id}: {r.n_keyframes} keyframes (VO tracked {r.vo_tracked_frac:.0%}, "
                f"scale from {r.scale_source}, speed-prior sigma "
                f"{r.water_speed_sigma_mps:.2f} m/s{_surge_text(r)}), poses {r.n_poses_frame} frame + {r.n_poses_rate} "
                f"rate, solver {r.solver}; VO {r.vo_s:.1f} s, build {r.build_s:.1f} s, "
                f"solve {r.solve_s:.1f} s over {r.n_solves} solves (hard iron refined by "
                f"{np.linalg.norm(r.hard_iron_correction_t) * 1e9:.0f} nT)"
            )
            for w in r.warnings:
                console.print(f"[yellow]warning:[/yellow] {w}")

    @app.command("odometry-eval")
    def odometry_eval(
        lake: Annotated[Path, typer.Option(help="lake root folder")] = Path("lake"),
        out: Annotated[Path, typer.Option(help="folder for the trajectory plots")] = Path(
            "odometry_eval"
        ),
        log: Annotated[str | None, typer.Option(help="one log id (default: every log)")] = None,
    ) -> None:
        """Compare poses, onboard_odom, VO-only and dead reckoning with ground_truth (evo)."""
        from rich.table import Table

        from pipelines.odometry.errors import OdometryError
        from pipelines.odometry.run import run_odometry_eval

        try:
            summary = run_odometry_eval(lake, out, log_id=log)
        except OdometryError as e:
            console.print(f"[red]error:[/red] {str(e).splitlines()[0]}")
            raise typer.Exit(1) from None
        for ev in summary.logs:
            t = Table(
                "trajectory", "n", "APE RMSE m", "% of dist", "APE max m", "RPE/10 m RMSE",
                "depth RMSE cm", title=f"{ev.log_id} vs ground truth; alignment: {ev.alignment}",
            )  # fmt: skip
            for m in ev.metrics:
                t.add_row(
                    m.name, str(m.n), f"{m.ape_rmse_m:.3f}", f"{m.ape_pct_distance:.2f}",
                    f"{m.ape_max_m:.2f}", f"{m.rpe_rmse_m:.3f}", f"{100 * m.depth_rmse_m:.1f}",
                )  # fmt: skip
            console.print(t)
            sc = ev.scale
            console.print(
                f"VO scale vs truth (scale from {sc.source}): {sc.n_tracked} tracked keyframes, "
                f"{sc.estimated_frac:.0%} with an estimate; within 5 %: {sc.within_5pct_all:.1%} "
                f"of tracked, {sc.within_5pct_estimated:.1%} of estimated; |error| median "
                f"{100 * sc.abs_err_median:.1f} %, p95 {100 * sc.abs_err_p95:.1f} %"
            )
            ps = ev.poses_scale
            if ps is not None:
                console.print(
                    f"smoothed poses' scale vs truth: within 5 % on {ps.within_5pct_all:.1%} of "
                    f"the tracked keyframes; |error| median {100 * ps.abs_err_median:.1f} %, "
                    f"p95 {100 * ps.abs_err_p95:.1f} %"
                )
            console.print(
                f"distance {ev.metrics[0].distance_m:.1f} m; plot {ev.plot}; "
                f"table in lake meta odometry_eval/{ev.log_id}"
            )
        for s in summary.skipped:
            console.print(f"[yellow]skipped:[/yellow] {s}")
