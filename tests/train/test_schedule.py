"""The learning-rate schedule: torch's cosine annealing in closed form, and a resumed cosine
run equal to an uninterrupted one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.train import preset, run_train
from pipelines.train.config import OptimConfig
from pipelines.train.schedule import lr_at, steps_per_epoch


def test_constant_is_lr_at_every_step() -> None:
    o = OptimConfig(lr=3e-4)
    assert {lr_at(o, s, 100) for s in range(0, 120, 7)} == {3e-4}


@pytest.mark.parametrize("min_fraction", [0.0, 0.1])
def test_cosine_matches_torch_cosine_annealing(min_fraction: float) -> None:
    o = OptimConfig(lr=1e-3, lr_schedule="cosine", lr_min_fraction=min_fraction)
    total = 37
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=o.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=total, eta_min=o.lr * min_fraction
    )
    for step in range(total + 1):
        assert lr_at(o, step, total) == pytest.approx(opt.param_groups[0]["lr"], rel=1e-9)
        opt.step()
        sched.step()


@settings(max_examples=60, deadline=None)
@given(
    st.floats(1e-6, 1.0),
    st.floats(0.0, 1.0),
    st.integers(1, 5000),
    st.integers(0, 6000),
    st.integers(0, 6000),
)
def test_cosine_falls_from_lr_to_its_floor(lr: float, f: float, total: int, a: int, b: int) -> None:
    o = OptimConfig(lr=lr, lr_schedule="cosine", lr_min_fraction=f)
    assert lr_at(o, 0, total) == pytest.approx(lr)
    assert lr_at(o, total, total) == pytest.approx(lr * f)
    lo, hi = sorted((a, b))
    assert lr * f * (1 - 1e-12) <= lr_at(o, hi, total) <= lr_at(o, lo, total) * (1 + 1e-12)


def test_steps_per_epoch_drops_the_remainder() -> None:
    assert steps_per_epoch(100, 32) == 3
    assert steps_per_epoch(10, 32) == 1


@pytest.mark.slow
def test_cosine_run_resumes_where_it_stopped(bc_lake: Path, tmp_path: Path) -> None:
    cfg = preset("tiny").with_overrides(optim={"lr_schedule": "cosine"})
    whole = run_train(bc_lake, out_dir=tmp_path / "whole", config=cfg)
    cut = run_train(bc_lake, out_dir=tmp_path / "cut", config=cfg, stop_after_epoch=1)
    assert not cut.finished
    done = run_train(bc_lake, out_dir=tmp_path / "cut", config=cfg)
    assert done.resumed_from_epoch == 1 and done.weights_sha256 == whole.weights_sha256
    constant = run_train(bc_lake, out_dir=tmp_path / "constant", config=preset("tiny"))
    assert constant.run_id != whole.run_id
    assert constant.weights_sha256 != whole.weights_sha256
    saved = json.loads((whole.run_dir / "config.json").read_text())
    assert saved["optim"]["lr_schedule"] == "cosine"
