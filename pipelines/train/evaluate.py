"""Offline evaluation: MC predictions over a dataset, accuracy, confusion, ECE; `evaluate_run`."""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from pipelines.train.config import TrainConfig
from pipelines.train.data import PolicyDataset, collate
from pipelines.train.inference import mc_predict
from pipelines.train.metrics import head_metrics
from pipelines.train.model import PolicyNet

__all__ = ["predict_dataset", "evaluate_model", "EvalSummary", "evaluate_run"]


def predict_dataset(
    model: PolicyNet, ds: PolicyDataset, *, n_samples: int, seed: int, batch_size: int = 64
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """MC-mean (yaw probs, pitch probs) (N, 7) and label indices (N,), in dataset order.

    The dropout noise is drawn from a generator seeded with ``seed``: deterministic.
    """
    gen = torch.Generator().manual_seed(seed)
    ys, ps, yl, pl_ = [], [], [], []
    for img, goal, yaw, pitch in DataLoader(
        ds, batch_size=batch_size, shuffle=False, collate_fn=collate
    ):
        r = mc_predict(
            model, img, goal if model.kind == "gc" else None, n_samples=n_samples, generator=gen
        )
        ys.append(r.yaw)
        ps.append(r.pitch)
        yl.append(yaw.numpy())
        pl_.append(pitch.numpy())
    return np.concatenate(ys), np.concatenate(ps), np.concatenate(yl), np.concatenate(pl_)


def evaluate_model(model: PolicyNet, ds: PolicyDataset, cfg: TrainConfig) -> dict[str, Any]:
    """Validation metrics of both heads (accuracy, ECE, entropy, confusion, reliability)."""
    y, p, yl, pl_ = predict_dataset(model, ds, n_samples=cfg.eval.mc_samples, seed=cfg.seed + 1)
    return {
        "n": len(yl),
        "mc_samples": cfg.eval.mc_samples,
        "yaw": head_metrics(y, yl, cfg.eval.ece_bins),
        "pitch": head_metrics(p, pl_, cfg.eval.ece_bins),
    }


@dataclass(frozen=True)
class EvalSummary:
    run_id: str
    run_dir: Path
    n_val: int
    acc_yaw: float
    acc_pitch: float
    ece_yaw: float
    ece_pitch: float
    data_matches: bool


def evaluate_run(run_dir: str | Path, *, lake_root: str | Path | None = None) -> EvalSummary:
    """Re-evaluate a run on its validation split: ``eval.json``, plots, a `runs` row
    (``kind='evaluate'``, run id ``<run>-eval``). The lake defaults to the run's own."""
    from pipelines.train.errors import CheckpointError
    from pipelines.train.lake_io import read_lake_data, write_run_row
    from pipelines.train.plots import plot_evaluation
    from pipelines.train.run import load_model, resolve_goal_mode
    from pipelines.version import PIPELINE_VERSION, code_version

    rd = Path(run_dir)
    try:
        info = json.loads((rd / "run.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{rd}: not a finished run directory (run.json: {e})") from None
    started = dt.datetime.now(dt.UTC)
    model, cfg = load_model(rd)
    lake = Path(lake_root) if lake_root is not None else Path(info["lake"])
    mode = resolve_goal_mode(cfg)
    data = read_lake_data(lake, cfg.data, kind=cfg.model.kind, read_goals=mode == "table")
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        ds = PolicyDataset(data.val, cfg.data, None, seed=cfg.seed, goal_mode=mode, epoch_offset=0)
        metrics = evaluate_model(model, ds, cfg)
    finally:
        torch.set_num_threads(torch_threads)
    metrics["data_hash"] = data.data_hash
    metrics["data_matches_training"] = data.data_hash == info["data_hash"]
    (rd / "eval.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
    plot_evaluation(metrics, rd / "plots")
    run_id = f"{info['run_id']}-eval"
    write_run_row(
        lake,
        run_id=run_id,
        kind="evaluate",
        config_hash=info["config_hash"],
        data_hash=data.data_hash,
        seed=cfg.seed,
        started_at=started,
        finished_at=dt.datetime.now(dt.UTC),
        metrics={k: v for k, v in metrics.items()},
        artifact_uri=str(rd.resolve()),
        config_json=json.dumps(cfg.model_dump(mode="json"), sort_keys=True),
        code_version=code_version("train"),
        pipeline_version=PIPELINE_VERSION,
    )
    return EvalSummary(
        run_id=run_id,
        run_dir=rd,
        n_val=int(metrics["n"]),
        acc_yaw=float(metrics["yaw"]["accuracy"]),
        acc_pitch=float(metrics["pitch"]["accuracy"]),
        ece_yaw=float(metrics["yaw"]["ece"]),
        ece_pitch=float(metrics["pitch"]["ece"]),
        data_matches=bool(metrics["data_matches_training"]),
    )
