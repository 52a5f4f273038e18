"""Two processes under torchrun (DDP, gloo) give the one-process result for the same global
batch, up to floating-point summation order.

Compared after one optimiser step: over many steps Adam amplifies summation-order noise in
near-zero gradients (its first steps move every weight by about lr * sign(g)), so longer runs
agree only statistically.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipelines.train import preset, run_train
from pipelines.train.checkpoint import load_weights
from pipelines.train.model import build_model


@pytest.mark.slow
def test_ddp_two_processes_match_one(bc_lake: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "tiny"\n[optim]\nepochs = 1\n[data]\nmax_samples = 16\n')
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path.cwd())}
    res = subprocess.run(
        [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "pipelines.train",
         "--lake", str(bc_lake), "--config", str(cfg), "--out", str(tmp_path / "ddp"),
         "--no-progress"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    one = run_train(
        bc_lake,
        out_dir=tmp_path / "one",
        config=preset("tiny", optim={"epochs": 1}, data={"max_samples": 16}),
    )
    ddp_dir = tmp_path / "ddp" / one.run_id
    a, _ = load_weights(ddp_dir / "model.safetensors")
    b, _ = load_weights(one.run_dir / "model.safetensors")
    assert a.keys() == b.keys()
    assert one.steps == 1
    init = build_model(preset("tiny").model, 0).state_dict()
    fl = [k for k in a if a[k].is_floating_point()]
    diff = sum(float(((a[k] - b[k]).double() ** 2).sum()) for k in fl) ** 0.5
    moved = sum(float(((b[k] - init[k]).double() ** 2).sum()) for k in fl) ** 0.5
    assert moved > 0.1 and diff < 1e-4 * moved, (diff, moved)
    for k in a:
        if not a[k].is_floating_point():
            assert torch.equal(a[k], b[k]), k
    assert '"world_size": 2' in (ddp_dir / "run.json").read_text()
