"""Build the static report: ``<out>/index.html`` and ``<out>/img/*.png`` from the lake.

Per log: sensor rates and gaps, VO outage stretches, the trajectory over the world and its
ATE where ground truth exists. Per run: training curves, accuracy, calibration; closed-loop
results. Each section appears when its data exists.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import polars as pl

from pipelines.report import plots
from pipelines.report.data import LogData, RunData, read_closed_loop, read_logs, read_runs
from pipelines.report.errors import ReportError
from pipelines.report.html import Section, render, table
from pipelines.report.stats import Ate, ate_translation, false_stretches, sensor_stats
from pipelines.version import PIPELINE_VERSION
from storage import Lake

__all__ = ["ReportSummary", "build_report"]


@dataclass(frozen=True)
class ReportSummary:
    """What the report holds."""

    path: Path
    n_logs: int
    n_runs: int
    n_images: int
    sections: tuple[str, ...]


def _safe(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", s)


def _span(d: LogData) -> tuple[int, int]:
    ts = [t for t in d.sensors.values() if t.size]
    if not ts:
        return 0, 1
    return min(int(t.min()) for t in ts), max(int(t.max()) for t in ts)


def _log_section(d: LogData, img: Path, out: Path) -> tuple[Section, int, Ate | None]:
    sec = Section(f"Log {d.log_id}", f"log-{_safe(d.log_id)}")
    r = d.row
    sec.text(
        f"source {r.get('source_uri')}, status {r.get('status')}, "
        f"{r.get('n_messages')} messages, {len(r.get('warnings') or [])} warning(s)"
    )
    n = 0
    t0, t1 = _span(d)
    stats = [sensor_stats(name, t) for name, t in d.sensors.items()]
    if stats:
        rows = [(s.name, s.n, s.rate_hz, s.n_gaps, s.max_gap_s) for s in stats]
        sec.html(table(["sensor", "samples", "rate (Hz)", "gaps", "max step (s)"], rows))
        p = plots.plot_sensors(stats, t0, t1, img / f"{_safe(d.log_id)}-sensors.png")
        sec.image(p.relative_to(out).as_posix(), "sensor rates and gaps")
        n += 1
    if d.vo_t is not None and d.vo_tracked is not None and d.vo_t.size:
        outs = false_stretches(d.vo_t, d.vo_tracked)
        longest = max(((b - a) / 1e9 for a, b in outs), default=0.0)
        sec.text(
            f"VO: {d.vo_t.size} keyframes, {int((~d.vo_tracked).sum())} untracked, "
            f"{len(outs)} outage stretch(es), longest {longest:.2f} s"
        )
        p = plots.plot_vo(d, t0, img / f"{_safe(d.log_id)}-vo.png")
        sec.image(p.relative_to(out).as_posix(), "VO outages")
        n += 1
    ate = None
    if d.poses_t is not None and d.poses_xyz is not None and d.poses_t.size:
        if d.gt_t is not None and d.gt_xyz is not None:
            ate = ate_translation(d.poses_t, d.poses_xyz, d.gt_t, d.gt_xyz)
        if ate is not None:
            sec.text(f"ATE (translation-aligned): RMSE {ate.rmse_m:.3f} m, max {ate.max_m:.3f} m "
                     f"over {ate.n} poses")  # fmt: skip
        p = plots.plot_trajectory(d, ate, img / f"{_safe(d.log_id)}-trajectory.png")
        sec.image(p.relative_to(out).as_posix(), "trajectory")
        n += 1
    return sec, n, ate


def _runs_sections(runs: list[RunData], img: Path, out: Path) -> tuple[list[Section], int]:
    secs: list[Section] = []
    n = 0
    with_acc = [r for r in runs if "accuracy" in r.metrics.get("yaw", {})]
    if runs:
        s = Section("Runs", "runs")
        rows = [
            (
                r.run_id,
                r.kind,
                r.metrics.get("yaw", {}).get("accuracy", ""),
                r.metrics.get("pitch", {}).get("accuracy", ""),
                r.metrics.get("yaw", {}).get("ece", ""),
                r.metrics.get("pitch", {}).get("ece", ""),
                str(r.row.get("finished_at") or ""),
            )
            for r in runs
        ]
        hdr = ["run", "kind", "acc yaw", "acc pitch", "ECE yaw", "ECE pitch", "finished"]
        s.html(table(hdr, rows))
        if with_acc:
            p = plots.plot_accuracy(with_acc, img / "runs-accuracy.png")
            s.image(p.relative_to(out).as_posix(), "accuracy per run")
            n += 1
        secs.append(s)
    for r in runs:
        has_hist = bool(r.metrics.get("history"))
        has_rel = any("reliability" in r.metrics.get(h, {}) for h in ("yaw", "pitch"))
        if not (has_hist or has_rel):
            continue
        s = Section(f"Run {r.run_id}", f"run-{_safe(r.run_id)}")
        s.text(f"kind {r.kind}, config {r.row.get('config_hash')}, data {r.row.get('data_hash')}")
        if has_hist:
            p = plots.plot_training(r, img / f"{_safe(r.run_id)}-training.png")
            s.image(p.relative_to(out).as_posix(), "training curves")
            n += 1
        if has_rel:
            p = plots.plot_calibration(r, img / f"{_safe(r.run_id)}-calibration.png")
            s.image(p.relative_to(out).as_posix(), "calibration")
            n += 1
        secs.append(s)
    return secs, n


def _closed_loop_section(cl: pl.DataFrame, img: Path, out: Path) -> tuple[Section | None, int]:
    if cl.height == 0:
        return None, 0
    groups = (
        cl.group_by("policy", "mission")
        .agg(
            pl.len().alias("episodes"),
            pl.col("reached").cast(pl.Float64).mean().alias("reached"),
            pl.col("collisions").sum().alias("collisions"),
            pl.col("time_s").mean().alias("time_s"),
            pl.col("path_m").mean().alias("path_m"),
        )
        .sort("policy", "mission")
    )
    s = Section("Closed loop", "closed-loop")
    rows = [
        (r["policy"], r["mission"], r["episodes"], r["reached"], r["collisions"], r["time_s"],
         r["path_m"])
        for r in groups.iter_rows(named=True)
    ]  # fmt: skip
    s.html(table(["policy", "mission", "episodes", "reached", "collisions", "time (s)",
                  "path (m)"], rows))  # fmt: skip
    bars = [(f"{r[0]}/{r[1]}", float(r[3] or 0.0), int(r[2])) for r in rows]
    p = plots.plot_closed_loop(bars, img / "closed-loop.png")
    s.image(p.relative_to(out).as_posix(), "closed-loop success")
    return s, 1


def build_report(
    lake_root: str | Path, out_dir: str | Path, *, max_logs: int = 50, max_runs: int = 20
) -> ReportSummary:
    """Write ``<out_dir>/index.html`` with its PNG plots (replacing an earlier report)."""
    lake = Lake(lake_root)
    out = Path(out_dir)
    img = out / "img"
    try:
        if img.exists():
            shutil.rmtree(img)
        img.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ReportError(f"report folder {out}: cannot write: {e.strerror}") from None
    logs = read_logs(lake, max_logs=max_logs)
    runs = read_runs(lake, max_runs=max_runs)
    sections: list[Section] = []
    n_img = 0
    overview = Section("Overview", "overview")
    ates: dict[str, Ate | None] = {}
    log_secs = []
    for d in logs:
        sec, k, ate = _log_section(d, img, out)
        log_secs.append(sec)
        ates[d.log_id] = ate
        n_img += k
    if logs:
        overview.html(
            table(
                ["log", "status", "messages", "duration (s)", "poses", "ATE RMSE (m)"],
                [
                    (
                        d.log_id,
                        d.row.get("status"),
                        d.row.get("n_messages"),
                        ((d.row.get("end_ns") or 0) - (d.row.get("start_ns") or 0)) / 1e9,
                        0 if d.poses_t is None else int(d.poses_t.size),
                        "" if ates[d.log_id] is None else ates[d.log_id].rmse_m,  # type: ignore[union-attr]
                    )
                    for d in logs
                ],
            )
        )
    else:
        overview.text("The lake has no logs yet.")
    sections.append(overview)
    sections += log_secs
    run_secs, k = _runs_sections(runs, img, out)
    sections += run_secs
    n_img += k
    cl_sec, k = _closed_loop_section(read_closed_loop(lake), img, out)
    if cl_sec is not None:
        sections.append(cl_sec)
        n_img += k
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    page = render(
        "nav2goal report",
        f"lake {lake.root} - {len(logs)} log(s), {len(runs)} run(s) - pipeline "
        f"{PIPELINE_VERSION} - {stamp}",
        sections,
    )
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return ReportSummary(path, len(logs), len(runs), n_img, tuple(s.title for s in sections))
