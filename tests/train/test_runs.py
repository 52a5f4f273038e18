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
    # what besides the code decides the weights bit for bit: package versions, the CPU's kernels
    env = info["environment"]
    assert env["packages"]["torch"] == torch.__version__ and env["packages"]["numpy"]
    assert env["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert env["cpu"]["model"] and env["python"].count(".") == 2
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


def test_hflip_mirrors_image_yaw_and_goal_side_together(gc_lake: Path) -> None:
    """A mirrored item is the plain item's image flipped left-right, its yaw class negated and
    its goal's y (left) negated; about half the items are mirrored; a function of the seed."""
    cfg = TINY.model_copy(update={"model": TINY.model.model_copy(update={"kind": "gc"})})
    data = read_lake_data(gc_lake, cfg.data, kind="gc", read_goals=True)
    off = cfg.augment.model_copy(update={"brightness": 0.0, "colour_cast": 0.0, "blur_prob": 0.0})
    plain, flip = (
        PolicyDataset(data.train, cfg.data, off.model_copy(update={"hflip": h}), seed=3,
                      goal_mode="table")
        for h in (False, True)
    )  # fmt: skip
    n, mirrored = min(len(plain), 60), 0
    for i in range(n):
        (a, ga, ya, pa), (b, gb, yb, pb) = plain[i], flip[i]
        assert int(pb) == int(pa)
        if torch.equal(a, b) and int(yb) == int(ya) and torch.equal(ga, gb):
            continue
        mirrored += 1
        assert torch.equal(b, torch.flip(a, dims=[2])) and int(yb) == 6 - int(ya)
        assert float(gb[0]) == float(ga[0]) and float(gb[1]) == -float(ga[1])
    assert 0.25 * n < mirrored < 0.75 * n
    again = PolicyDataset(data.train, cfg.data, flip.augment, seed=3, goal_mode="table")
    assert all(torch.equal(again[i][0], flip[i][0]) for i in range(n))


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


# lr 0.1 on 32 samples overfits at once: validation loss is lowest after epoch 1 of 5
OVERFIT = preset("tiny", optim={"lr": 0.1, "epochs": 5}, data={"max_samples": 32})


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    from pipelines.train.checkpoint import load_weights

    return load_weights(path)[0]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_model_is_the_best_epoch_and_resume_keeps_it(bc_lake: Path, tmp_path: Path) -> None:
    from pipelines.train.checkpoint import load_checkpoint
    from pipelines.train.run import load_model
    from pipelines.train.selection import best_index

    full = run_train(bc_lake, out_dir=tmp_path / "full", config=OVERFIT)
    hist = json.loads((full.run_dir / "history.json").read_text())
    losses = [h["val_loss"] for h in hist]
    sel = int(np.argmin(losses))
    assert full.finished and len(hist) == 5 and not full.stopped_early
    assert 0 < sel < 4, losses  # the fixture overfits: the best epoch is neither end
    assert full.selected_epoch == sel == best_index(hist, "val_loss")
    m = _metrics(full.run_dir)
    assert m["selection"] == {  # type: ignore[comparison-overlap]
        "epoch": sel, "metric": "val_loss", "value": losses[sel], "last_epoch": 4,
        "stopped_early": False, "patience": None,
    }  # fmt: skip
    info = json.loads((full.run_dir / "run.json").read_text())
    assert info["selected_epoch"] == sel and info["epochs_run"] == 5
    row = Lake(bc_lake).read("runs", full.run_id).row(0, named=True)
    assert json.loads(row["metrics"])["selection"]["epoch"] == sel
    # model.safetensors holds epoch `sel`'s weights; the checkpoint keeps the last epoch's
    model_w = _tensors(full.run_dir / "model.safetensors")
    ck_model, _, ck_meta, ck_extra = load_checkpoint(full.run_dir / "checkpoint.safetensors")
    assert _same(model_w, ck_extra["best"]) and not _same(model_w, ck_model)
    assert ck_meta["epoch"] == 4 and ck_meta["best_epoch"] == sel
    last, _ = load_model(full.run_dir, which="last")
    assert _same(last.state_dict(), ck_model)
    # the metrics are those of the selected weights (evaluate_run reloads model.safetensors)
    assert evaluate_run(full.run_dir).acc_yaw == m["yaw"]["accuracy"]  # type: ignore[index]
    # interrupted right after the best epoch: its last weights are the full run's model;
    # resumed to the end it gives the uninterrupted run's files
    cut = run_train(bc_lake, out_dir=tmp_path / "cut", config=OVERFIT, stop_after_epoch=sel + 1)
    assert not cut.finished and cut.selected_epoch == -1
    assert _same(load_checkpoint(cut.run_dir / "checkpoint.safetensors")[0], model_w)
    done = run_train(bc_lake, out_dir=tmp_path / "cut", config=OVERFIT)
    assert done.resumed_from_epoch == sel + 1 and done.selected_epoch == sel
    assert done.weights_sha256 == full.weights_sha256 == _sha(full.run_dir / "model.safetensors")
    assert _metrics(done.run_dir) == m


@pytest.mark.slow
def test_early_stopping_and_select_choices(bc_lake: Path, tmp_path: Path) -> None:
    full = run_train(bc_lake, out_dir=tmp_path / "full", config=OVERFIT)
    hist = json.loads((full.run_dir / "history.json").read_text())
    sel = full.selected_epoch
    es_cfg = OVERFIT.with_overrides(optim={"patience": 1})
    es = run_train(bc_lake, out_dir=tmp_path / "es", config=es_cfg)
    es_hist = json.loads((es.run_dir / "history.json").read_text())
    # stops at the first epoch that does not improve, with the same training up to there
    assert es.finished and es.stopped_early and es.epochs_done == sel + 2 == len(es_hist) < 5
    assert es_hist == hist[: sel + 2]
    assert es.selected_epoch == sel
    assert _same(
        _tensors(es.run_dir / "model.safetensors"), _tensors(full.run_dir / "model.safetensors")
    )
    assert _metrics(es.run_dir)["selection"]["stopped_early"] is True  # type: ignore[index]
    # a finished, early-stopped run is not trained further when called again
    again = run_train(bc_lake, out_dir=tmp_path / "es", config=es_cfg)
    assert again.epochs_done == es.epochs_done and again.weights_sha256 == es.weights_sha256
    # select 'last': the last epoch's weights, as the checkpoint holds them
    last = run_train(
        bc_lake, out_dir=tmp_path / "last", config=OVERFIT.with_overrides(optim={"select": "last"})
    )
    from pipelines.train.checkpoint import load_checkpoint

    assert last.selected_epoch == 4
    ck = load_checkpoint(last.run_dir / "checkpoint.safetensors")[0]
    assert _same(_tensors(last.run_dir / "model.safetensors"), ck)
    # select 'val_acc': the first epoch of the highest mean validation accuracy
    acc = run_train(
        bc_lake,
        out_dir=tmp_path / "acc",
        config=OVERFIT.with_overrides(optim={"select": "val_acc"}),
    )
    mean_acc = [(h["val_acc_yaw"] + h["val_acc_pitch"]) / 2 for h in hist]
    assert acc.selected_epoch == int(np.argmax(mean_acc))


@pytest.mark.slow
def test_class_balance_trains_another_model(bc_lake: Path, bc_run: Path, tmp_path: Path) -> None:
    cfg = TINY.with_overrides(optim={"class_balance": 1.0})
    s = run_train(bc_lake, out_dir=tmp_path / "bal", config=cfg)
    assert s.finished and s.run_id != bc_run.name  # the config is part of the run's identity
    assert s.weights_sha256 != _sha(bc_run / "model.safetensors")
    again = run_train(bc_lake, out_dir=tmp_path / "bal2", config=cfg)
    assert again.weights_sha256 == s.weights_sha256  # still deterministic
