"""End-to-end training runs on synthetic lakes: reproducibility, resume, goal sensitivity,
evaluation, the `runs` table, export and the CLI."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import polars as pl
import pytest
import torch
from typer.testing import CliRunner

from pipelines.policy import Policy
from pipelines.train import evaluate_run, load_policy, preset, run_train
from pipelines.train.config import TrainConfig
from pipelines.train.data import PolicyDataset, decode_image
from pipelines.train.export import export_run
from pipelines.train.lake_io import read_lake_data
from storage import Lake

TINY = preset("tiny")


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _metrics(run_dir: Path) -> dict[str, object]:
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.fixture(scope="module")
def bc_run(bc_lake: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    s = run_train(bc_lake, out_dir=tmp_path_factory.mktemp("runs_a"), config=TINY)
    assert s.finished and s.epochs_done == 3
    return s.run_dir


@pytest.mark.slow
def test_same_seed_identical_weights_other_seed_differs(
    bc_lake: Path, bc_run: Path, tmp_path: Path
) -> None:
    again = run_train(bc_lake, out_dir=tmp_path / "b", config=TINY)
    assert again.run_id == bc_run.name
    assert _sha(again.run_dir / "model.safetensors") == _sha(bc_run / "model.safetensors")
    assert again.weights_sha256 == _sha(bc_run / "model.safetensors")
    assert _metrics(again.run_dir) == _metrics(bc_run)
    other = run_train(bc_lake, out_dir=tmp_path / "c", config=TINY.with_overrides(seed=1))
    assert other.weights_sha256 != again.weights_sha256


@pytest.mark.slow
def test_resume_equals_uninterrupted(bc_lake: Path, bc_run: Path, tmp_path: Path) -> None:
    first = run_train(bc_lake, out_dir=tmp_path, config=TINY, stop_after_epoch=1)
    assert not first.finished and first.epochs_done == 1
    assert not (first.run_dir / "model.safetensors").exists()
    done = run_train(bc_lake, out_dir=tmp_path, config=TINY)
    assert done.resumed_from_epoch == 1 and done.finished
    assert done.weights_sha256 == _sha(bc_run / "model.safetensors")
    assert _metrics(done.run_dir) == _metrics(bc_run)


def test_run_records_lineage_and_learns(bc_lake: Path, bc_run: Path) -> None:
    runs = Lake(bc_lake).read("runs", bc_run.name)
    assert runs.height == 1
    row = runs.row(0, named=True)
    info = json.loads((bc_run / "run.json").read_text())
    assert row["data_hash"] == info["data_hash"] and row["seed"] == 0
    assert row["code_version"] and row["config_hash"] and row["kind"] == "train-bc"
    assert TrainConfig.model_validate_json(row["config_json"]) == TINY
    m = json.loads(row["metrics"])
    assert set(m["yaw"]) >= {"accuracy", "ece", "confusion"} and "timing" in m
    assert np.asarray(m["yaw"]["confusion"]).sum() == m["n"]
    # the blob task is learnable: well above chance (1/7) after three tiny epochs
    assert m["yaw"]["accuracy"] > 0.3
    for png in ("training_curves.png", "confusion.png", "reliability.png"):
        img = cv2.imread(str(bc_run / "plots" / png))
        assert img is not None and img.shape[0] > 100


def test_evaluate_run_reproduces_training_metrics(bc_lake: Path, bc_run: Path) -> None:
    s = evaluate_run(bc_run)
    m = _metrics(bc_run)
    assert s.data_matches and s.n_val == m["n"]
    assert s.acc_yaw == m["yaw"]["accuracy"] and s.ece_pitch == m["pitch"]["ece"]  # type: ignore[index]
    assert Lake(bc_lake).read("runs", f"{bc_run.name}-eval")["kind"].to_list() == ["evaluate"]


def test_dataset_images_match_their_frames(bc_lake: Path) -> None:
    cfg = TINY
    data = read_lake_data(bc_lake, cfg.data, kind="bc", read_goals=False)
    ds = PolicyDataset(data.val, cfg.data, None, seed=0, goal_mode="none")
    frames = Lake(bc_lake).read("frames")
    for i in (0, len(ds) // 2, len(ds) - 1):
        r = data.val.frame.row(i, named=True)
        jpg = frames.filter(
            (pl.col("log_id") == r["log_id"]) & (pl.col("frame_idx") == r["frame_idx"])
        )["image"][0]
        img, _, yaw, pitch = ds[i]
        assert torch.equal(
            (img * 255).round().byte().permute(1, 2, 0), torch.from_numpy(decode_image(jpg, 32, 48))
        )
        assert int(yaw) == r["yaw_class"] + 3 and int(pitch) == r["pitch_class"] + 3
    # the split is by segment: no (log, segment) in both
    tr = set(data.train.frame.select("log_id", "segment_id").unique().iter_rows())
    va = set(data.val.frame.select("log_id", "segment_id").unique().iter_rows())
    assert tr and va and not tr & va
    # augmentation is a function of (seed, epoch, item)
    aug = PolicyDataset(
        data.train,
        cfg.data,
        cfg.augment.model_copy(update={"blur_prob": 0.5}),
        seed=3,
        goal_mode="none",
    )
    a1 = aug[5][0]
    aug.set_epoch(1)
    a2 = aug[5][0]
    aug.set_epoch(0)
    assert torch.equal(aug[5][0], a1) and not torch.equal(a1, a2)


@pytest.mark.slow
def test_gc_policy_yaw_follows_goal_left_to_right(gc_lake: Path, tmp_path: Path) -> None:
    cfg = preset("tiny", model={"kind": "gc", "goal_scale_m": 1.0}, optim={"epochs": 6})
    s = run_train(gc_lake, out_dir=tmp_path, config=cfg)
    assert s.finished
    pol = load_policy(s.run_dir, n_samples=8, smoothing_alpha=1.0)
    assert isinstance(pol, Policy)
    data = read_lake_data(gc_lake, cfg.data, kind="gc", read_goals=False)
    imgs = [cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) for b in data.val.jpeg[:24]]
    classes = np.arange(-3, 4)
    means = []
    for gy in np.linspace(2.0, -2.0, 7):  # goal moves from the left (+y) to the right
        ys = [pol.predict(im, np.array([1.0, gy]))[0] for im in imgs]
        assert all(abs(y.sum() - 1) < 1e-9 for y in ys)
        means.append(float(np.mean([y @ classes for y in ys])))
    assert np.all(np.diff(means) < 0), means  # positive yaw = turn left
    assert means[0] - means[-1] > 0.3, means
    # the materialised goals table trains too (k goals of the relabel stage)
    t = run_train(
        gc_lake,
        out_dir=tmp_path,
        config=cfg.with_overrides(data={"goal_source": "table"}, optim={"epochs": 1}),
    )
    assert (
        t.finished
        and json.loads((t.run_dir / "metrics.json").read_text())["goal_source"] == "table"
    )


def test_export_matches_eager(bc_run: Path) -> None:
    reports = export_run(bc_run)
    assert [r.path.name for r in reports] == ["policy.ts", "policy.onnx"]
    assert reports[0].max_abs_diff <= 1e-5
    assert "reference" not in reports[1].checked or reports[1].max_abs_diff <= 1e-4
    ts = torch.jit.load(str(reports[0].path))
    y, p = ts(torch.rand(1, 3, 32, 48), torch.zeros(1, 2))
    assert y.shape == (1, 7) and torch.allclose(y.sum(), torch.tensor(1.0))


def test_policy_smoothing_and_errors(bc_run: Path) -> None:
    from pipelines.train.errors import PolicyError

    pol = load_policy(bc_run, n_samples=4, smoothing_alpha=0.5)
    img = np.zeros((60, 80, 3), np.uint8)
    img2 = np.full((60, 80, 3), 200, np.uint8)
    raw1 = pol.predict_raw(img, None).yaw[0]
    pol.reset()
    s1, _ = pol.predict(img, None)
    s2, _ = pol.predict(img2, None)
    raw2 = pol.last.yaw[0]  # type: ignore[union-attr]
    assert np.allclose(s1, raw1)  # same noise stream after reset
    assert np.allclose(s2, 0.5 * raw2 + 0.5 * s1)
    with pytest.raises(PolicyError, match="uint8"):
        pol.predict(img.astype(np.float32), None)


def test_cli_train_and_evaluate(bc_lake: Path, tmp_path: Path) -> None:
    from pipelines.cli import app

    r = CliRunner()
    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "tiny"\n[optim]\nepochs = 1\n')
    res = r.invoke(
        app,
        [
            "train",
            "--lake",
            str(bc_lake),
            "--config",
            str(cfg),
            "--seed",
            "2",
            "--out",
            str(tmp_path / "runs"),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    run_dir = next((tmp_path / "runs").iterdir())
    assert "bc-s2" in res.output and (run_dir / "model.safetensors").is_file()
    res = r.invoke(app, ["evaluate", "--run", str(run_dir)])
    assert res.exit_code == 0 and "accuracy yaw" in res.output, res.output
    res = r.invoke(
        app,
        [
            "train",
            "--lake",
            str(tmp_path / "nothing"),
            "--out",
            str(tmp_path / "r2"),
            "--no-progress",
        ],
    )
    assert res.exit_code == 1 and "table 'samples' is empty" in res.output
    cfg.write_text("[optim]\nlr = -1\n")
    res = r.invoke(
        app, ["train", "--lake", str(bc_lake), "--config", str(cfg), "--out", str(tmp_path / "r3")]
    )
    assert res.exit_code == 1 and "optim.lr" in res.output
