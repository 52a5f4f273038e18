"""The experiment's scales and the phase cache key."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.closedloop.config import EpisodeConfig
from pipelines.closedloop.errors import ConfigError
from pipelines.closedloop.experiment import SCALES, ExperimentConfig


def test_scales_and_phase_key() -> None:
    assert set(SCALES) == {"quick", "medium", "large", "paper"}
    med = ExperimentConfig.scale("medium", seed=2)
    large = ExperimentConfig.scale("large", seed=2)
    assert large.expert_logs * large.expert_minutes == 60.0 and large.phase_key() != med.phase_key()
    assert large.episode == med.episode  # the data grows; the gc's goals reach farther
    assert (med.gc_tau, large.gc_tau, large.gc_goal_floor_m) == (90, 105, 4.0)
    assert med.gc_goal_floor_m is None
    assert med.seed == 2 and med.trials == 30 and med.n_waypoints == 10
    # the evaluation's fields do not change the key of the cached data and training ...
    ev = med.model_copy(update={"trials": 5, "episode": EpisodeConfig(time_slack=1.0)})
    assert ev.phase_key() == med.phase_key()
    # ... the data's and training's do
    assert med.model_copy(update={"explore_minutes": 1.0}).phase_key() != med.phase_key()
    cut = med.model_copy(update={"phase2_collision_cut_s": (6.0, 2.0)})  # phase 2's samples
    assert cut.phase_key() != med.phase_key() and cut.gc_key() != med.gc_key()
    assert ExperimentConfig.scale("medium", seed=3).phase_key() != med.phase_key()
    with pytest.raises(ConfigError, match="scale"):
        ExperimentConfig.scale("huge")


def test_gc_key_follows_gc_training_only() -> None:
    med = ExperimentConfig.scale("medium")
    other = med.model_copy(update={"gc_tau": 45})
    assert other.phase_key() == med.phase_key() and other.gc_key() != med.gc_key()
    more = med.model_copy(update={"gc_train_overrides": {}})
    assert more.phase_key() == med.phase_key() and more.gc_key() != med.gc_key()
    plain = med.model_copy(update={"gc_tau": None, "gc_train_overrides": {}})
    assert plain.gc_key() == plain.phase_key()
    # an ensemble keeps the one-network gc as member 0 and adds members of their own key
    ens = med.model_copy(update={"gc_members": 3})
    assert ens.phase_key() == med.phase_key() and ens.gc_key(0) == med.gc_key()
    keys = {ens.gc_key(i) for i in range(3)} | {plain.gc_key(1)}
    assert len(keys) == 4 and [ens.gc_seed(i) for i in range(3)] == [0, 100, 200]
    # the expert's logs in the gc's data: same phases, another gc (every member)
    mix = med.model_copy(update={"gc_with_expert": True})
    assert mix.phase_key() == med.phase_key() and mix.gc_key() != med.gc_key()
    assert mix.gc_key(1) not in {med.gc_key(1), mix.gc_key()}
    assert not ExperimentConfig.scale("large").gc_with_expert  # the paper: phase 2 alone
    # the gc started from the bc, whole or with the bc's backbone held: a gc of its own each
    starts = {med.model_copy(update={"gc_from_bc": v}).gc_key() for v in ("none", "full", "frozen")}
    assert len(starts) == 3 and med.gc_key() in starts
    assert (
        ExperimentConfig.scale("large").with_overrides(["gc_from_bc=frozen"]).gc_from_bc == "frozen"
    )


def test_phase_key_follows_the_code_that_makes_the_data(monkeypatch: pytest.MonkeyPatch) -> None:
    """Another version of a data stage's code (the odometry's, as ``code_version`` reports
    it) changes the key; the evaluation's source does not enter it."""
    from pipelines import version
    from pipelines.closedloop import experiment

    med = ExperimentConfig.scale("medium")
    before = med.phase_key()
    assert (
        "odometry" in experiment._PHASE_CODE
        and "closedloop/evaluate.py" not in experiment._PHASE_CODE
    )
    real = version.code_version

    def edited(stage: str | None = None) -> str:
        return real(stage) + ("+" if stage == "odometry" else "")

    b1 = med.phase1_key()
    monkeypatch.setattr(experiment, "code_version", edited)
    assert med.phase_key() != before and med.phase1_key() != b1


def test_phase1_key_keeps_the_bc_when_only_phase_2_changes() -> None:
    """Phase 2's own fields (its logs, exploration, the fence, its collision cut) rebuild phase
    2 and keep phase 1's expert logs and bc; phase 1's fields change both keys."""
    from pipelines.closedloop.config import ExplorationConfig

    med = ExperimentConfig.scale("medium")
    for change in ({"explore_fence_m": None}, {"explore_shield": True},
                   {"explore_ceiling_m": 4.0}, {"explore_label_pitch": True}, {"explore_minutes": 1.0}, {"plain_logs": 3},
                   {"exploration": ExplorationConfig(seed=5)},
                   {"phase2_collision_cut_s": (6.0, 2.0)}):  # fmt: skip
        other = med.model_copy(update=change)
        assert other.phase1_key() == med.phase1_key(), change
        assert other.phase_key() != med.phase_key(), change
    for change in ({"expert_minutes": 1.0}, {"tau": 20}, {"seed": 4},
                   {"train_overrides": {"optim": {"epochs": 2}}}):  # fmt: skip
        other = med.model_copy(update=change)
        assert other.phase1_key() != med.phase1_key(), change
        assert other.phase_key() != med.phase_key(), change
    ev = med.model_copy(update={"trials": 5, "gc_tau": 45})
    assert ev.phase1_key() == med.phase1_key()
    assert med.explore_fence_m == ExperimentConfig.scale("large").explore_fence_m == 12.0
    assert ExperimentConfig.scale("quick").explore_fence_m is None  # toy logs stay in the middle


def test_label_round_keeps_the_expert_logs_and_first_bc() -> None:
    """The labelled round's fields rebuild it and phase 2 (its bc drives phase 2) but keep
    phase 1's expert logs and first bc; phase 1's fields change all three keys."""
    med = ExperimentConfig.scale("medium").model_copy(update={"label_logs": 2})
    for change in ({"label_logs": 3}, {"label_minutes": 1.0}, {"label_fence_m": 12.0},
                   {"label_ceiling_m": 4.0}, {"label_action": "sample"}):  # fmt: skip
        other = med.model_copy(update=change)
        assert other.phase1_key() == med.phase1_key(), change
        assert other.label_key() != med.label_key(), change
        assert other.phase_key() != med.phase_key(), change
    other = med.model_copy(update={"expert_minutes": 1.0})
    assert other.phase1_key() != med.phase1_key() and other.label_key() != med.label_key()
    ev = med.model_copy(update={"trials": 5, "explore_minutes": 1.0})
    assert ev.label_key() == med.label_key()
    assert ExperimentConfig().label_logs == 0  # the paper's scale: bc from the expert's runs


def test_overrides_set_fields_by_name_and_name_what_is_wrong() -> None:
    """``--set FIELD=VALUE``: JSON values, tables merged into the field's table, the rest of
    the config and its keys kept; a bad item names the field."""
    for name in SCALES:
        cfg = ExperimentConfig.scale(name, seed=1)
        assert cfg.with_overrides([]) == cfg  # the dump validates back to the same config
    large = ExperimentConfig.scale("large", seed=3)
    tau = large.with_overrides(["gc_tau=120", "gc_goal_clip_m=null"])
    assert tau.gc_tau == 120 and tau.gc_goal_clip_m is None and tau.trials == large.trials
    assert tau.phase_key() == large.phase_key() and tau.gc_key() != large.gc_key()
    ep = large.with_overrides(['episode={"action": "mode"}', "world=calm", "eval_mc_samples=1"])
    assert ep.episode.action == "mode" and ep.world == "calm" and ep.eval_mc_samples == 1
    assert ep.gc_key() == large.gc_key()  # the evaluation's fields keep every phase
    assert ep.episode.time_slack == large.episode.time_slack  # merged, not replaced
    cut = large.with_overrides(["collision_cut_s=[1.0, 0.5]"])
    assert cut.collision_cut_s == (1.0, 0.5)
    over = large.with_overrides(['train_overrides={"optim": {"epochs": 3}}'])
    assert over.train_overrides["optim"] == {"epochs": 3, "batch_size": 32}
    assert over.phase1_key() != large.phase1_key()
    for bad, match in (("gc_tau", "FIELD=VALUE"), ("=3", "FIELD=VALUE"),
                       ("gc_taus=3", "unknown field 'gc_taus'"), ("gc_tau=0", "'gc_tau'"),
                       ("episode={\"action\": \"fly\"}", "'episode.action'")):  # fmt: skip
        with pytest.raises(ConfigError, match=match):
            large.with_overrides([bad])


@pytest.mark.parametrize(
    ("item", "message"),
    [("gc_taus=3", "unknown field 'gc_taus'"), ("gc_tau=-1", "field 'gc_tau'"),
     ("gc_tau", "FIELD=VALUE")],
)  # fmt: skip
def test_experiment_cli_refuses_a_bad_override_before_it_writes(
    tmp_path: Path, item: str, message: str
) -> None:
    from typer.testing import CliRunner

    from pipelines.cli import app

    lake = tmp_path / "lake"
    r = CliRunner().invoke(app, ["experiment", "paper", "--lake", str(lake), "--quick",
                                 "--set", "trials=2", "--set", item])  # fmt: skip
    assert r.exit_code == 1 and message in " ".join(r.output.split()), r.output
    assert "Traceback" not in r.output and not lake.exists()
