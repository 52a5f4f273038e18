"""run_relabel end to end on synthetic lakes: tables, determinism, splits, stats, CLI."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from pipelines.relabel import GoalSampler, JoinConfig, RelabelConfig, RelabelError, run_relabel
from pipelines.relabel.goals import body_frame_goal
from storage import Lake
from tests.relabel.conftest import SynthLog, write_log

Factory = Callable[..., tuple[Lake, list[SynthLog]]]


def _bytes(lake: Lake, table: str) -> dict[str, bytes]:
    return {f.rsplit(table + "/", 1)[1]: Path(f).read_bytes() for f in lake.files(table)}


def test_tables_are_byte_identical_on_rerun_and_per_log_stable(lake_factory: Factory) -> None:
    lake, logs = lake_factory(n_logs=3, n=90, frame_gaps=((30, 36),))
    cfg = RelabelConfig(tau=12, seed=5, k=3)
    s1 = run_relabel(lake.root, config=cfg)
    assert s1.logs == tuple(lg.log_id for lg in logs) and s1.n_segments == 6
    b_samples, b_goals = _bytes(lake, "samples"), _bytes(lake, "goals")
    assert len(b_goals) == 3
    s2 = run_relabel(lake.root, config=cfg)
    assert _bytes(lake, "samples") == b_samples and _bytes(lake, "goals") == b_goals
    assert s2.split_id == s1.split_id
    # another seed changes the goals, not the samples
    run_relabel(lake.root, config=cfg.model_copy(update={"seed": 6}))
    assert _bytes(lake, "samples") == b_samples and _bytes(lake, "goals") != b_goals
    # adding a log leaves the other logs' goals byte-identical
    run_relabel(lake.root, config=cfg)
    write_log(lake, "ffffffffffffffff", 50, seed=99)
    s3 = run_relabel(lake.root, config=cfg)
    assert len(s3.logs) == 4
    after = _bytes(lake, "goals")
    assert all(after[k] == v for k, v in b_goals.items())


def test_goals_table_matches_geometry_and_the_training_sampler(lake_factory: Factory) -> None:
    lake, logs = lake_factory(n_logs=2, n=80, action_gaps=((40, 44),))
    cfg = RelabelConfig(tau=10, seed=1, k=2, negative_fraction=0.2)
    summary = run_relabel(lake.root, config=cfg)
    samples = lake.read("samples")
    goals = lake.read("goals").sort("log_id", "t_ns", "k")
    assert summary.n_goals == goals.height and summary.n_negative == int(goals["negative"].sum())
    assert 0 < summary.n_negative < goals.height
    j = goals.join(
        samples.select("log_id", "t_ns", "x", "y", "yaw"), on=["log_id", "t_ns"]
    ).join(
        samples.select("log_id", pl.col("t_ns").alias("goal_t_ns"), pl.col("x").alias("x1"),
                       pl.col("y").alias("y1"), pl.col("segment_id").alias("seg1"),
                       pl.col("step").alias("step1")),
        on=["log_id", "goal_t_ns"],
    )  # fmt: skip
    assert j.height == goals.height
    gx, gy = body_frame_goal(*(j[c].to_numpy() for c in ("x", "y", "yaw", "x1", "y1")))
    np.testing.assert_allclose(j["gx"].to_numpy(), gx, atol=1e-9)
    np.testing.assert_allclose(j["gy"].to_numpy(), gy, atol=1e-9)
    pos = j.filter(~pl.col("negative"))
    assert (pos["seg1"] == pos["segment_id"]).all()
    assert (pos["step1"] - pos["step"] == pos["dt_steps"]).all()
    assert (pos["dt_steps"] >= 1).all() and (pos["dt_steps"] <= 10).all()
    neg = j.filter(pl.col("negative"))
    assert (neg["seg1"] != neg["segment_id"]).all() and (neg["dt_steps"] == -1).all()
    assert set(goals["tau"].unique().to_list()) == {10} and set(goals["seed"].unique()) == {1}
    # the training loader's sampler, epoch 0, is the materialised table
    sampler = GoalSampler(samples, tau=10, seed=1, k=2, negative_fraction=0.2)
    fresh = sampler.frame(0).sort("log_id", "t_ns", "k")
    assert fresh.equals(goals.select(fresh.columns))
    assert not sampler.frame(1).equals(fresh)


def test_splits_by_log_and_segment_never_by_frame(lake_factory: Factory) -> None:
    lake, logs = lake_factory(n_logs=10, n=40, frame_gaps=((20, 25),))
    s = run_relabel(lake.root, config=RelabelConfig(tau=5, seed=3))
    sp = lake.read("splits", s.split_id)
    assert sp.height == 20 and set(sp["by"].to_list()) == {"log"}
    per_log = sp.group_by("log_id").agg(
        pl.col("split").n_unique().alias("n"), pl.col("split").first()
    )
    assert (per_log["n"] == 1).all()
    assert per_log.filter(pl.col("split") == "val").height == 2  # 80/20 of 10 logs
    s2 = run_relabel(
        lake.root, config=RelabelConfig(tau=5, seed=3, split_by="segment", val_fraction=0.25)
    )
    assert s2.split_id != s.split_id and s2.split_counts == {"train": 15, "val": 5}
    sp2 = lake.read("splits", s2.split_id)
    # every sample gets exactly one split through its (log, segment): never split by frame
    samples = lake.read("samples")
    joined = samples.join(sp2, on=["log_id", "segment_id"], how="left")
    assert joined.height == samples.height and joined["split"].null_count() == 0
    assert (
        joined.group_by("log_id", "segment_id").agg(pl.col("split").n_unique())["split"] == 1
    ).all()
    # a seeded split: the same seed gives the same id, another seed another assignment
    s3 = run_relabel(
        lake.root, config=RelabelConfig(tau=5, seed=4, split_by="segment", val_fraction=0.25)
    )
    assert s3.split_id != s2.split_id
    assert (
        run_relabel(
            lake.root, config=RelabelConfig(tau=5, seed=3, split_by="segment", val_fraction=0.25)
        ).split_id
        == s2.split_id
    )
    assert lake.read_meta("stats/splits")["split_id"] == s2.split_id


def test_stats_beside_the_data_and_duckdb_query(lake_factory: Factory) -> None:
    sigma = np.where(np.arange(60) < 10, 2.0, 0.1)
    lake, logs = lake_factory(n_logs=2, n=60, sigma=sigma)
    s = run_relabel(lake.root, config=RelabelConfig(tau=8, seed=0, k=2, goal_format="polar"))
    st = lake.read_meta("stats/samples")
    samples = lake.read("samples")
    assert st["count"] == samples.height == 120 and st["n_quality_ok"] == 100
    hist = st["yaw_class"]["hist"]
    assert sum(hist.values()) == 120
    for c in range(-3, 4):
        assert hist[str(c)] == samples.filter(pl.col("yaw_class") == c).height
    gs = lake.read_meta("stats/goals")
    goals = lake.read("goals")
    assert gs["count"] == goals.height == s.n_goals and gs["goal_format"] == "polar"
    assert gs["config"]["tau"] == 8 and gs["split_id"] == s.split_id
    np.testing.assert_allclose(gs["g_range"]["quantiles"]["q50"], goals["g_range"].median())
    # sigma gate: the first 10 frames of each log get no goal and serve as none
    bad = samples.filter(~pl.col("quality_ok")).select("log_id", "t_ns")
    assert goals.join(bad, on=["log_id", "t_ns"], how="semi").height == 0
    assert (
        goals.join(bad.rename({"t_ns": "goal_t_ns"}), on=["log_id", "goal_t_ns"], how="semi").height
        == 0
    )
    # the docs' DuckDB query
    q = lake.query(
        "SELECT log_id, count(*) AS n, quantile_cont(g_range, [0.05, 0.5, 0.95]) AS q "
        "FROM goals WHERE NOT negative GROUP BY log_id ORDER BY log_id"
    )
    assert q["log_id"].to_list() == [lg.log_id for lg in logs]
    np.testing.assert_allclose(
        q["q"][0][1], goals.filter(pl.col("log_id") == logs[0].log_id)["g_range"].median()
    )


def test_label_file_override_csv_and_parquet(lake_factory: Factory, tmp_path: Path) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=40)
    lab = pl.DataFrame({"log_id": [log.log_id] * 5 + ["unknownlog"], "frame_idx": [1, 2, 3, 4, 5, 1],
                        "yaw_class": [-3, -3, 2, 2, 0, 1], "pitch_class": [1] * 6})  # fmt: skip
    for path in (tmp_path / "labels.csv", tmp_path / "labels.parquet"):
        lab.write_csv(path) if path.suffix == ".csv" else lab.write_parquet(path)
        s = run_relabel(lake.root, config=RelabelConfig(tau=4, seed=0, labels=path))
        assert s.n_labelled == 5 and s.labels_unmatched == 1
        out = lake.read("samples").filter(pl.col("label_source") == "label").sort("frame_idx")
        assert out["frame_idx"].to_list() == [1, 2, 3, 4, 5]
        assert out["yaw_class"].to_list() == [-3, -3, 2, 2, 0]
    assert lake.read_meta("stats/samples")["label_source"] == {"action": 35, "label": 5}


def test_missing_inputs_are_reported(lake_factory: Factory) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=20)
    lake.write_partition("frames", "eeeeeeeeeeeeeeee", lake.read("frames", log.log_id).with_columns(
        pl.lit("eeeeeeeeeeeeeeee").alias("log_id")))  # fmt: skip
    write_log(lake, "dddddddddddddddd", 20, seed=4, action_gaps=((0, 20),))  # no action at all
    s = run_relabel(lake.root, config=RelabelConfig(tau=4, seed=0, negative_fraction=0.3))
    assert s.skipped == (("eeeeeeeeeeeeeeee", "no poses partition (run odometry first)"),)
    assert s.logs == (log.log_id, "dddddddddddddddd") and s.n_samples == 20
    assert lake.read("samples", "dddddddddddddddd").height == 0
    assert lake.read("goals", "dddddddddddddddd").height == 0
    with pytest.raises(RelabelError, match="nosuchlog"):
        run_relabel(lake.root, config=RelabelConfig(tau=4, seed=0, log_ids=("nosuchlog",)))
    with pytest.raises(RelabelError, match="no samples"):
        run_relabel(lake.root, config=RelabelConfig(tau=4, seed=0, log_ids=("eeeeeeeeeeeeeeee",)))


def test_cli(lake_factory: Factory, tmp_path: Path) -> None:
    lake, logs = lake_factory(n_logs=2, n=30)
    runner = CliRunner()
    r = runner.invoke(app, ["relabel", "--lake", str(lake.root), "--tau", "6", "--seed", "2", "--k", "2",
                            "--split-by", "segment", "--goal-format", "polar"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "goals" in r.output and lake.read("goals").height > 0
    assert lake.read_meta("stats/goals")["goal_format"] == "polar"
    for args, msg in [
        (["--lake", str(tmp_path / "none"), "--tau", "6", "--seed", "1"], "no such folder"),
        (["--lake", str(lake.root), "--tau", "0", "--seed", "1"], "tau"),
        (
            ["--lake", str(lake.root), "--tau", "3", "--seed", "1", "--goal-format", "x"],
            "goal_format",
        ),
        (
            [
                "--lake",
                str(lake.root),
                "--tau",
                "3",
                "--seed",
                "1",
                "--labels",
                str(tmp_path / "l.csv"),
            ],
            "labels",
        ),
        (
            ["--lake", str(lake.root), "--tau", "3", "--seed", "1", "--label-heads", "pitch,roll"],
            "label_heads",
        ),
    ]:
        r = runner.invoke(app, ["relabel", *args])
        assert r.exit_code == 1, r.output
        assert msg in r.output and "Traceback" not in r.output
        assert len(r.output.strip().splitlines()) <= 2


def _log_row(lake: Lake, log_id: str, collisions: list[tuple[int, str]]) -> None:
    """The ``logs`` row ingest writes, with the simulator's logged collisions."""
    run = {"collisions_json": json.dumps([[t, kind, 0.0, 0.0, -2.0] for t, kind in collisions])}
    lake.write_partition("logs", log_id, {
        "log_id": [log_id], "source_uri": ["test"], "sha256": ["0"], "bytes": [0],
        "start_ns": [0], "end_ns": [0], "n_messages": [0], "topics": [[]], "status": ["ok"],
        "warnings": [[]], "pipeline_version": ["test"], "ingested_at": [None],
        "metadata_json": [json.dumps({"nav2goal.run": run})],
    })  # fmt: skip


def test_collision_cut_reads_the_logged_collisions(lake_factory: Factory) -> None:
    lake, (a, b) = lake_factory(n_logs=2, n=120)
    _log_row(lake, a.log_id, [(int(a.t_ns[60]), "terrain"), (int(a.t_ns[20]), "edge")])
    cut = RelabelConfig(tau=12, seed=1, join=JoinConfig(collision_cut_s=(1.05, 0.55)))
    s = run_relabel(lake.root, config=cut)
    by_log = {r.log_id: r for r in s.reports}
    assert by_log[a.log_id].dropped_collision == 6 + 1 + 3  # terrain only, by default (6 Hz)
    assert by_log[b.log_id].dropped_collision == 0  # no logs row: nothing logged, nothing cut
    t = lake.read("samples", a.log_id)["t_ns"].to_numpy()
    assert not np.any((t >= a.t_ns[54]) & (t <= a.t_ns[63])) and by_log[a.log_id].n_segments == 2
    # no goal is drawn across the cut: each goal lies in its sample's segment
    g = lake.read("goals", a.log_id).join(
        lake.read("samples", a.log_id).select("t_ns", "segment_id"), on="t_ns"
    )
    assert g.height > 0 and set(g["segment_id"].unique().to_list()) == {0, 1}
    seg_end = lake.read("samples", a.log_id).group_by("segment_id").agg(pl.col("t_ns").max())
    lim = dict(seg_end.iter_rows())
    assert all(tg <= lim[sid] for tg, sid in g.select("goal_t_ns", "segment_id").iter_rows())
    both = cut.model_copy(
        update={
            "join": JoinConfig(collision_cut_s=(1.05, 0.55), collision_kinds=("terrain", "edge"))
        }
    )
    s2 = run_relabel(lake.root, config=both)
    assert {r.log_id: r.dropped_collision for r in s2.reports}[a.log_id] == 2 * 10
    runner = CliRunner()
    r = runner.invoke(app, ["relabel", "--lake", str(lake.root), "--tau", "6", "--seed", "2",
                            "--collision-cut", "1.05", "0.55"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert lake.read("samples", a.log_id).height == 120 - 10
