"""A gc started from a bc's weights: it starts as the bc for every goal, a held backbone stays
the bc's through training, and the run id names the weights it started from."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.train import preset, run_train
from pipelines.train.config import TrainConfig
from pipelines.train.errors import ConfigError
from pipelines.train.model import build_model
from pipelines.train.run import load_model
from pipelines.train.warm_start import warm_start

TINY = preset("tiny")


@pytest.fixture(scope="module")
def bc_run(bc_lake: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_train(bc_lake, out_dir=tmp_path_factory.mktemp("warm_bc"), config=TINY).run_dir


def _gc_cfg(bc_run: Path, **init: object) -> TrainConfig:
    return TINY.with_overrides(
        model={"kind": "gc"}, data={"tau": 2}, init={"run": str(bc_run), **init}
    )


@settings(max_examples=20, deadline=None)
@given(gx=st.floats(-40, 40), gy=st.floats(-40, 40), seed=st.integers(0, 5))
def test_multiply_gc_starts_as_the_bc_for_any_goal(
    bc_run: Path, gx: float, gy: float, seed: int
) -> None:
    bc, cfg = load_model(bc_run)
    gc = build_model(cfg.model.model_copy(update={"kind": "gc"}), seed)
    warm_start(gc, bc_run)
    gc.eval()
    x = torch.rand(
        3,
        3,
        cfg.data.image_height,
        cfg.data.image_width,
        generator=torch.Generator().manual_seed(seed),
    )
    noise = bc.draw_noise(3, 2, torch.Generator().manual_seed(seed))
    with torch.no_grad():
        a, b = bc(x, None, noise, 2), gc(x, torch.tensor([[gx, gy]] * 3), noise, 2)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_concat_gc_starts_as_the_bc(bc_run: Path) -> None:
    bc, cfg = load_model(bc_run)
    gc = build_model(cfg.model.model_copy(update={"kind": "gc", "goal_combine": "concat"}), 1)
    warm_start(gc, bc_run)
    gc.eval()
    x = torch.rand(2, 3, cfg.data.image_height, cfg.data.image_width)
    noise = bc.draw_noise(2, 1, torch.Generator().manual_seed(3))
    f = bc.in_dim  # the goal's columns are zero: any dropout draw on them changes nothing
    gnoise = [torch.cat([noise[0], torch.rand(1, 2, f)], dim=2), noise[1], noise[2]]
    with torch.no_grad():
        a, b = bc(x, None, noise), gc(x, torch.tensor([[9.0, -4.0], [-2.0, 7.0]]), gnoise)
    torch.testing.assert_close(a, b)


@pytest.mark.slow
def test_frozen_backbone_stays_the_bcs_and_the_run_records_its_start(
    gc_lake: Path, bc_run: Path, tmp_path: Path
) -> None:
    frozen = run_train(gc_lake, out_dir=tmp_path, config=_gc_cfg(bc_run, freeze_backbone=True))
    full = run_train(gc_lake, out_dir=tmp_path, config=_gc_cfg(bc_run))
    fresh = run_train(
        gc_lake, out_dir=tmp_path, config=TINY.with_overrides(model={"kind": "gc"}, data={"tau": 2})
    )
    assert len({frozen.run_id, full.run_id, fresh.run_id}) == 3
    bc = load_model(bc_run)[0].state_dict()
    held, moved = (
        load_model(frozen.run_dir)[0].state_dict(),
        load_model(full.run_dir)[0].state_dict(),
    )
    for k, v in bc.items():
        if k.startswith("backbone."):  # weights and batch-norm statistics alike
            assert torch.equal(held[k], v), k
    assert any(not torch.equal(moved[k], v) for k, v in bc.items() if k.startswith("backbone."))
    assert not torch.equal(held["trunk.layer.weight"], bc["trunk.layer.weight"])
    gc_cfg = load_model(frozen.run_dir)[1].model
    concat = build_model(gc_cfg.model_copy(update={"goal_combine": "concat"}), 0)
    with pytest.raises(ConfigError, match="combines the goal by multiply, this run by concat"):
        warm_start(concat, frozen.run_dir)
    info = json.loads((frozen.run_dir / "run.json").read_text())
    assert info["init_run"] == str(bc_run)
    assert (
        info["init_weights_sha256"]
        == json.loads((bc_run / "run.json").read_text())["weights_sha256"]
    )


def test_bad_starts_are_named(bc_lake: Path, bc_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="freeze_backbone needs run"):
        TINY.with_overrides(init={"freeze_backbone": True})
    missing = TINY.with_overrides(init={"run": str(tmp_path / "nowhere")})
    with pytest.raises(ConfigError, match="init.run: .*nowhere.*finished run"):
        run_train(bc_lake, out_dir=tmp_path, config=missing)
    wide = TINY.with_overrides(model={"width": 16}, init={"run": str(bc_run)})
    with pytest.raises(ConfigError, match="width/hidden"):
        run_train(bc_lake, out_dir=tmp_path, config=wide)


def test_cli_starts_a_gc_from_a_bc(gc_lake: Path, bc_run: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pipelines.cli import app

    r = CliRunner()
    base = [
        "train",
        "--lake",
        str(gc_lake),
        "--model",
        "gc",
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    res = r.invoke(app, [*base, "--freeze-backbone"])
    assert res.exit_code == 1 and "freeze_backbone needs run" in res.output, res.output
    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "tiny"\n[optim]\nepochs = 1\n[data]\ntau = 2\n')
    res = r.invoke(
        app, [*base, "--config", str(cfg), "--init-from", str(bc_run), "--freeze-backbone"]
    )
    assert res.exit_code == 0, res.output
    run_dir = next(tmp_path.glob("gc-s0-*"))
    info = json.loads((run_dir / "run.json").read_text())
    assert info["init_run"] == str(bc_run)
    assert json.loads((run_dir / "config.json").read_text())["init"]["freeze_backbone"] is True
