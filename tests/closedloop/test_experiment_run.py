"""The paper's experiment end to end at the toy scale: every phase through the stages' real
entry functions (simulator, ingest, odometry, relabel, training, Reef, Replay), then a rerun
served from the phase caches that gives the same evaluation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipelines.closedloop.config import ClosedLoopConfig
from pipelines.closedloop.evaluate import make_policy
from pipelines.closedloop.experiment import ExperimentConfig, run_experiment
from storage import Lake
from tests.closedloop.conftest import mcap_metadata


@pytest.mark.slow
def test_quick_experiment_reports_every_phase_and_reruns_from_its_caches(tmp_path: Path) -> None:
    cfg = ExperimentConfig.quick(seed=0)
    lake, out = tmp_path / "lake", tmp_path / "out"
    first: list[str] = []
    s = run_experiment(lake, out_dir=out, config=cfg, log=first.append)
    doc = json.loads(s.report.read_text())
    names = {k.split(" (")[0] for k in doc["aggregates"]}
    assert {"gc", "direct", "gc_missions", "direct_missions"} <= names
    for a in doc["aggregates"].values():
        assert 0.0 <= a["reached"]["lo"] <= a["reached"]["value"] <= a["reached"]["hi"] <= 1.0
    assert {"exploration", "bc_plain"} <= set(doc["diversity"])
    rr = doc["collision_rate_ratio"]
    n = doc["diversity"]["exploration"]["collisions"] + doc["diversity"]["bc_plain"]["collisions"]
    assert rr["n"] == n and rr["lo"] <= rr["hi"]
    assert math.isnan(rr["value"]) if n == 0 else rr["lo"] <= rr["value"] <= rr["hi"]
    assert len(doc["agreement"]) == cfg.agreement_trials
    lin = doc["lineage"]  # what each training read and made, to compare two builds
    assert len(lin["bc"]["weights_sha256"]) == 64 and set(lin["bc"]["table_hashes"]) >= {"samples"}
    assert lin["gc_members"][0]["data_hash"] != lin["bc"]["data_hash"]
    assert lin["bc"]["environment"] == doc["environment"]  # one process: one environment
    assert all(p.exists() and p.stat().st_size > 0 for p in s.plots)
    md = (out / "experiment.md").read_text()
    assert "Terrain collision rate, exploration / plain BC" in md and "Replay vs Reef" in md
    rows = Lake(lake).read("closed_loop")
    assert rows.height == 2 * cfg.trials + 2 * cfg.mission_trials  # gc and direct, no clip
    assert not any("reusing" in m for m in first)

    again: list[str] = []
    s2 = run_experiment(lake, out_dir=out, config=cfg, log=again.append)
    assert sum("reusing" in m for m in again) == 3  # phase 1, phase 2, gc training
    assert s2.aggregates == s.aggregates and s2.comparison == s.comparison
    assert s2.agreement == s.agreement

    # a two-network gc ensemble: the first network from the cache, the second trained
    ens: list[str] = []
    s3 = run_experiment(lake, out_dir=out, config=cfg.model_copy(update={"gc_members": 2}),
                        log=ens.append)  # fmt: skip
    assert sum("reusing" in m for m in ens) == 3
    doc3 = json.loads(s3.report.read_text())
    members = doc3["runs"]["gc_members"]
    assert len(members) == 2 and members[0] == s.runs["gc"] and Path(members[1]).is_dir()
    gc_ids = set(Lake(lake).read("closed_loop").filter(pl.col("policy") == "gc")["run_id"])
    assert "+".join(Path(m).name for m in members) in gc_ids

    # gc learning from the expert's logs too: phases 1 and 2 reused, a lake of both sets of logs
    mix: list[str] = []
    s4 = run_experiment(lake, out_dir=out, config=cfg.model_copy(update={"gc_with_expert": True}),
                        log=mix.append)  # fmt: skip
    assert sum("reusing" in m for m in mix) == 2
    both = Lake(out / "lake_gc").read("logs")["log_id"].to_list()
    expert = Lake(out / "lake_expert").read("logs")["log_id"].to_list()
    explore = Lake(lake).read("logs")["log_id"].to_list()
    assert (
        sorted(both) == sorted(expert + explore) and len(both) == cfg.expert_logs + cfg.explore_logs
    )
    lin4 = json.loads(s4.report.read_text())["lineage"]["gc_members"][0]
    assert lin4["data_hash"] != lin["gc_members"][0]["data_hash"]
    assert s4.runs["gc"] != s.runs["gc"] and Path(s4.runs["gc"]).parent == out / "runs"

    # the gc started from the bc, its backbone held: phases 1 and 2 reused, another gc
    warm: list[str] = []
    s6 = run_experiment(lake, out_dir=out, config=cfg.model_copy(update={"gc_from_bc": "frozen"}),
                        log=warm.append)  # fmt: skip
    assert sum("reusing" in m for m in warm) == 2 and s6.runs["gc"] != s.runs["gc"]
    info = json.loads((Path(s6.runs["gc"]) / "run.json").read_text())
    assert info["init_run"] == s.runs["bc"]

    # the bc as a prior on these real runs: the gc's yaw times the bc's ** 0.5, the pitch the gc's
    opts = ClosedLoopConfig(mc_samples=4, seed=3)
    prior = make_policy("gc", s.runs["gc"], opts.model_copy(update={
        "behaviour_run": s.runs["bc"], "behaviour_weight": 0.5, "behaviour_heads": ("yaw",)}))  # fmt: skip
    gc, bc = make_policy("gc", s.runs["gc"], opts), make_policy("bc", s.runs["bc"], opts)
    w, h = cfg.camera_wh
    image = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
    goal = np.array([6.0, -2.0])
    (py, pp), (gy, gp), (by, _) = (
        prior.predict(image, goal),
        gc.predict(image, goal),
        bc.predict(image, None),
    )
    np.testing.assert_allclose(py, gy * by**0.5 / np.sum(gy * by**0.5), rtol=1e-5)
    np.testing.assert_allclose(pp, gp, rtol=1e-6)


@pytest.mark.slow
def test_quick_experiment_with_the_labelled_round(tmp_path: Path) -> None:
    """Phase 1's labelled round at the toy scale: the first bc's runs labelled by the expert,
    bc trained again on both (its own test: the main quick test is long already)."""
    cfg = ExperimentConfig.quick(seed=0).model_copy(
        update={"label_logs": 1, "label_ceiling_m": 3.5}
    )
    lake, out = tmp_path / "lake", tmp_path / "out"
    lab: list[str] = []
    s5 = run_experiment(lake, out_dir=out, config=cfg, log=lab.append)
    first = json.loads((out / "cache" / "phase1.json").read_text())["value"]
    assert any("labelled runs" in m for m in lab)
    samples = Lake(out / "lake_bc").read("samples")
    n_label = samples.filter(pl.col("label_source") == "label").height
    assert 0 < n_label < samples.height  # the expert's own logs keep their actions
    assert set(samples.filter(pl.col("label_source") == "label")["action_source"]) == {"policy"}
    assert s5.runs["bc"] != first["run_dir"] and Path(s5.runs["bc"]).parent == out / "runs"
    (label_log,) = sorted((out / "logs" / "label").glob("*.mcap"))
    meta = mcap_metadata(label_log)  # the labelled runs swam under the ceiling
    assert meta["nav2goal.run"]["altitude_ceiling_m"] == "3.5"

    # phase 2's pitch labelled by the expert: phase 1 reused, the same runs (the labeller draws
    # from a generator of its own), their yaw as executed and their pitch the expert's
    key = ["log_id", "t_ns"]
    executed = Lake(lake).read("samples").select(*key, "yaw_class", "pitch_class")
    pitch: list[str] = []
    s7 = run_experiment(lake, out_dir=out, config=cfg.model_copy(update={
        "explore_label_pitch": True}), log=pitch.append)  # fmt: skip
    assert sum("reusing" in m for m in pitch) == 2 and s7.runs["gc"] != s5.runs["gc"]
    relabelled = Lake(lake).read("samples")
    assert set(relabelled["label_source"]) == {"label"}
    labels = pl.read_parquet(tmp_path / "lake.labels.parquet")  # the runs', with their log ids
    assert set(labels["log_id"]) == set(executed["log_id"])
    both = executed.join(relabelled, on=key, suffix="_new").join(labels, on=key, suffix="_expert")
    assert both.height == executed.height == relabelled.height
    assert (both["yaw_class"] == both["yaw_class_new"]).all()
    assert (both["pitch_class_new"] == both["pitch_class_expert"]).all()
    assert (both["pitch_class"] != both["pitch_class_new"]).any()
    plain = Lake(out / "lake_bc_plain").read("samples")
    assert set(plain["label_source"]) == {"action"}  # the contrast keeps what it executed


def test_a_rebuilt_phase_empties_only_a_lake_of_its_own_logs(tmp_path: Path) -> None:
    """Before a rebuilt phase 2 the experiment's lake is emptied when all its logs came from
    the experiment's logs folder (else the old build's logs and splits mix in); a lake holding
    other logs is refused and left as it was."""
    from pipelines import sim
    from pipelines.closedloop.errors import ExperimentError
    from pipelines.closedloop.experiment import _clear_experiment_lake
    from pipelines.ingest import ingest_log
    from tests.closedloop.conftest import SMALL

    out = tmp_path / "out"
    small = SMALL.model_copy(update={"render_down": False})
    lakes = {}
    for name, where in (("ours", out / "logs" / "explore"), ("theirs", tmp_path / "field")):
        log = sim.simulate_log(where, seed=3, minutes=0.05, config=small)
        ingest_log(log, tmp_path / name)
        lakes[name] = tmp_path / name
    _clear_experiment_lake(lakes["ours"], out / "logs")
    assert lakes["ours"].is_dir() and not Lake(lakes["ours"]).has("logs")
    with pytest.raises(ExperimentError, match="did not make"):
        _clear_experiment_lake(lakes["theirs"], out / "logs")
    assert Lake(lakes["theirs"]).has("logs")
    _clear_experiment_lake(tmp_path / "none", out / "logs")  # nothing there: nothing to do
