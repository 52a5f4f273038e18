"""`run_train`: one reproducible training run from the lake into a run directory.

Run directory ``<out>/<run_id>/``: ``config.json`` (resolved), ``run.json`` (lineage),
``model.safetensors`` (weights), ``checkpoint.safetensors`` (model + optimiser, each epoch),
``history.json``, ``metrics.json`` (deterministic), ``timing.json``, ``plots/*.png``.

Reproducibility: every random draw is a function of (seed, epoch, step or item); torch runs
with deterministic algorithms and a fixed thread count. Under ``torchrun`` (WORLD_SIZE > 1)
the process group is gloo; each global batch is split across processes, batch norm uses the
global batch's statistics and dropout noise is drawn for the global batch and sliced, so the
result equals one process with the same global batch up to floating-point summation order.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader

from pipelines.train.checkpoint import load_checkpoint, load_weights, save_checkpoint, save_weights
from pipelines.train.config import TrainConfig, config_hash
from pipelines.train.data import GoalMode, PolicyDataset
from pipelines.train.errors import CheckpointError, ConfigError
from pipelines.train.evaluate import evaluate_model, predict_dataset
from pipelines.train.inference import MCPolicy
from pipelines.train.lake_io import read_lake_data, write_run_row
from pipelines.train.loss import policy_loss
from pipelines.train.metrics import accuracy
from pipelines.train.model import PolicyNet, build_model
from pipelines.version import PIPELINE_VERSION, code_version

__all__ = ["TrainSummary", "run_train", "load_model", "load_policy", "resolve_goal_mode"]


@dataclass(frozen=True)
class TrainSummary:
    run_id: str
    run_dir: Path
    kind: str
    n_train: int
    n_val: int
    epochs_done: int
    finished: bool
    steps: int
    val_acc_yaw: float
    val_acc_pitch: float
    weights_sha256: str
    images_per_s: float
    world_size: int
    resumed_from_epoch: int


def resolve_goal_mode(cfg: TrainConfig) -> GoalMode:
    """'none' for bc; for gc the configured goal source ('auto': resample if relabel's
    sampler is importable, else the materialised table)."""
    if cfg.model.kind == "bc":
        return "none"
    src = cfg.data.goal_source
    if src == "auto":
        try:
            import pipelines.relabel.sampler  # noqa: F401

            return "resample"
        except ImportError:
            return "table"
    return src


def _seed_gen(*key: int) -> torch.Generator:
    s = np.random.SeedSequence(list(key)).generate_state(2, np.uint64)
    return torch.Generator().manual_seed(int(s[0] >> np.uint64(1)))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _dist() -> tuple[int, int, bool]:
    """(rank, world size, whether this call created the process group)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, False
    created = False
    if not dist.is_initialized():
        dist.init_process_group("gloo")
        created = True
    return dist.get_rank(), dist.get_world_size(), created


def _batches(n: int, batch: int, world: int, seed: int, epoch: int) -> list[np.ndarray]:
    perm = np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([seed, epoch, 7]))
    ).permutation(n)
    nb = max(1, n // batch)
    out = [perm[i * batch : (i + 1) * batch] for i in range(nb)]
    return [b[: len(b) - len(b) % world] for b in out if len(b) >= world]


def _val_pass(model: PolicyNet, ds: PolicyDataset, cfg: TrainConfig) -> dict[str, float]:
    y, p, yl, pl_ = predict_dataset(model, ds, n_samples=cfg.eval.mc_samples, seed=cfg.seed + 1)
    eps = 1e-12
    nll = -np.log(y[np.arange(len(yl)), yl] + eps) - np.log(p[np.arange(len(pl_)), pl_] + eps)
    return {
        "val_loss": float(nll.mean()),
        "val_acc_yaw": accuracy(y, yl),
        "val_acc_pitch": accuracy(p, pl_),
    }


def run_train(
    lake_root: str | Path,
    *,
    out_dir: str | Path,
    config: TrainConfig,
    resume: bool = True,
    stop_after_epoch: int | None = None,
    progress: bool = False,
) -> TrainSummary:
    """Train ``config`` on the lake's samples; returns where the run went and how it did.

    ``resume``: continue from the run directory's checkpoint when one exists (same config
    and data, else :class:`CheckpointError`). ``stop_after_epoch`` ends the call after that
    many epochs (an interruption, for tests); the run finishes on a later call.
    """
    rank, world, created = _dist()
    import cv2

    threads0, det0 = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    cv_threads0 = cv2.getNumThreads()
    cv2.setNumThreads(1)  # decoding in the loader must not compete with torch's threads
    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)
    try:
        return _train(
            lake_root, Path(out_dir), config, resume, stop_after_epoch, progress, rank, world
        )
    finally:
        torch.set_num_threads(threads0)
        torch.use_deterministic_algorithms(det0)
        cv2.setNumThreads(cv_threads0)
        if created:
            dist.destroy_process_group()


def _train(
    lake_root: str | Path,
    out_dir: Path,
    config: TrainConfig,
    resume: bool,
    stop_after_epoch: int | None,
    progress: bool,
    rank: int,
    world: int,
) -> TrainSummary:
    started = dt.datetime.now(dt.UTC)
    if config.optim.batch_size % world:
        raise ConfigError(
            f"optim.batch_size {config.optim.batch_size} is not a multiple of {world} processes"
        )
    mode = resolve_goal_mode(config)
    cfg = config.with_overrides(data={"goal_source": mode}) if config.model.kind == "gc" else config
    data = read_lake_data(lake_root, cfg.data, kind=cfg.model.kind, read_goals=mode == "table")
    chash = config_hash(cfg)
    run_id = (
        f"{cfg.model.kind}-s{cfg.seed}-"
        + hashlib.sha256(f"{chash}{data.data_hash}".encode()).hexdigest()[:10]
    )
    rd = out_dir / run_id
    cfg_json = json.dumps(cfg.model_dump(mode="json"), indent=1, sort_keys=True)
    if rank == 0:
        rd.mkdir(parents=True, exist_ok=True)
        (rd / "config.json").write_text(cfg_json)

    seed = cfg.seed
    model = build_model(cfg.model, seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    history: list[dict[str, Any]] = []
    start_epoch, step = 0, 0
    ckpt = rd / "checkpoint.safetensors"
    if resume and ckpt.is_file():
        mstate, ostate, meta = load_checkpoint(ckpt)
        if meta.get("config_hash") != chash or meta.get("data_hash") != data.data_hash:
            raise CheckpointError(
                f"{ckpt}: checkpoint is of another config or data; remove it or use a new --out"
            )
        model.load_state_dict(mstate)
        opt.load_state_dict(ostate)
        torch.set_rng_state(meta_rng(meta))
        start_epoch, step, history = (
            int(meta["epoch"]) + 1,
            int(meta["step"]),
            list(meta["history"]),
        )
    resumed_from = start_epoch

    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, broadcast_buffers=False)
    train_ds = PolicyDataset(data.train, cfg.data, cfg.augment, seed=seed, goal_mode=mode)
    val_ds = PolicyDataset(data.val, cfg.data, None, seed=seed, goal_mode=mode, epoch_offset=0)
    n_train = len(data.train)
    gc = cfg.model.kind == "gc"
    o = cfg.optim
    images, train_time = 0, 0.0

    bar = _progress(progress and rank == 0)
    task = (
        bar.add_task(
            "train", total=cfg.optim.epochs, completed=start_epoch, loss=float("nan"), ips=0.0
        )
        if bar
        else None
    )
    if bar:
        bar.start()
    epoch = start_epoch - 1
    try:
        for epoch in range(start_epoch, cfg.optim.epochs):
            train_ds.set_epoch(epoch)
            batches = _batches(len(train_ds), o.batch_size, world, seed, epoch)
            local = [b.reshape(world, -1)[rank] for b in batches]
            loader = DataLoader(
                train_ds, batch_sampler=[x.tolist() for x in local], num_workers=cfg.data.num_workers,
                worker_init_fn=_worker_init,
            )  # fmt: skip
            model.train()
            losses = []
            t0 = time.perf_counter()
            for (img, goal, yaw, pitch), gb in zip(loader, batches, strict=True):
                lb = len(gb) // world
                noise = [
                    u[:, rank * lb : (rank + 1) * lb]
                    for u in model.draw_noise(len(gb), 1, _seed_gen(seed, step, 11))
                ]
                yl, pl_ = net(img, goal if gc else None, noise)
                reg = model.regulariser(n_train=n_train, length_scale=cfg.model.length_scale)
                parts = policy_loss(
                    yl, pl_, yaw, pitch, reg,
                    label_smoothing=o.label_smoothing, lambda_1=o.lambda_1, lambda_2=o.lambda_2,
                )  # fmt: skip
                opt.zero_grad(set_to_none=True)
                parts.total.backward()  # type: ignore[no-untyped-call]
                opt.step()
                lv = parts.total.detach().clone()
                if world > 1:
                    dist.all_reduce(lv)
                    lv /= world
                losses.append(float(lv))
                step += 1
                images += len(gb)
                if bar and task is not None:
                    el = time.perf_counter() - t0
                    bar.update(task, loss=losses[-1], ips=len(losses) * len(gb) / max(el, 1e-9))
            train_time += time.perf_counter() - t0
            rec: dict[str, Any] = {
                "epoch": epoch,
                "steps": step,
                "train_loss": float(np.mean(losses)),
            }
            if rank == 0:
                rec.update(_val_pass(model, val_ds, cfg))
                rec["dropout_p"] = model.dropout_p()
                history.append(rec)
                save_checkpoint(
                    ckpt, model.state_dict(), opt.state_dict(),
                    {"epoch": epoch, "step": step, "history": history, "config_hash": chash,
                     "data_hash": data.data_hash, "torch_rng": torch.get_rng_state().tolist()},
                )  # fmt: skip
            if world > 1:
                dist.barrier()
            if bar and task is not None:
                bar.update(task, advance=1)
            if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
                break
    finally:
        if bar:
            bar.stop()

    finished = epoch + 1 >= cfg.optim.epochs
    ips = images / train_time if train_time > 0 else 0.0
    weights = rd / "model.safetensors"
    metrics: dict[str, Any] = {}
    if rank == 0 and finished:
        meta = {"run_id": run_id, "config": cfg.model_dump(mode="json")}
        save_weights(weights, model.state_dict(), meta)
        metrics = evaluate_model(model, val_ds, cfg)
        metrics.update(
            history=history, dropout_p=model.dropout_p(), n_train=n_train, n_val=len(data.val),
            split_id=data.split_id, goal_source=mode,
        )  # fmt: skip
        (rd / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
        (rd / "history.json").write_text(json.dumps(history, indent=1, sort_keys=True))
        timing = {
            "images_per_s": ips,
            "train_s": train_time,
            "world_size": world,
            "threads": cfg.threads,
        }
        (rd / "timing.json").write_text(json.dumps(timing, indent=1))
        info = {
            "run_id": run_id, "lake": str(Path(lake_root).resolve()), "config_hash": chash,
            "data_hash": data.data_hash, "table_hashes": data.table_hashes, "split_id": data.split_id,
            "split_source": data.split_source, "code_version": code_version("train"), "seed": seed,
            "world_size": world, "weights_sha256": _sha256(weights),
        }  # fmt: skip
        (rd / "run.json").write_text(json.dumps(info, indent=1, sort_keys=True))
        from pipelines.train.plots import plot_evaluation, plot_history

        plot_history(history, rd / "plots" / "training_curves.png")
        plot_evaluation(metrics, rd / "plots")
        write_run_row(
            lake_root, run_id=run_id, kind=f"train-{cfg.model.kind}", config_hash=chash,
            data_hash=data.data_hash, seed=seed, started_at=started, finished_at=dt.datetime.now(dt.UTC),
            metrics={**metrics, "timing": timing}, artifact_uri=str(rd.resolve()), config_json=cfg_json,
            code_version=code_version("train"), pipeline_version=PIPELINE_VERSION,
        )  # fmt: skip
    if world > 1:
        dist.barrier()
    last = history[-1] if history else {}
    return TrainSummary(
        run_id=run_id,
        run_dir=rd,
        kind=cfg.model.kind,
        n_train=n_train,
        n_val=len(data.val),
        epochs_done=epoch + 1,
        finished=finished,
        steps=step,
        val_acc_yaw=float(
            metrics.get("yaw", {}).get("accuracy", last.get("val_acc_yaw", float("nan")))
        ),
        val_acc_pitch=float(
            metrics.get("pitch", {}).get("accuracy", last.get("val_acc_pitch", float("nan")))
        ),
        weights_sha256=_sha256(weights) if weights.is_file() and finished else "",
        images_per_s=ips,
        world_size=world,
        resumed_from_epoch=resumed_from,
    )


def meta_rng(meta: dict[str, Any]) -> torch.Tensor:
    return torch.tensor(meta["torch_rng"], dtype=torch.uint8)


def _worker_init(_: int) -> None:
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _progress(on: bool) -> Any:
    if not on:
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("epoch"), MofNCompleteColumn(), BarColumn(),
        TextColumn("loss {task.fields[loss]:.3f}"), TextColumn("{task.fields[ips]:.0f} img/s"),
        TimeElapsedColumn(),
    )  # fmt: skip


def load_model(run_dir: str | Path) -> tuple[PolicyNet, TrainConfig]:
    """The trained network (eval mode) and its resolved config, loaded without unpickling."""
    rd = Path(run_dir)
    try:
        cfg = TrainConfig.model_validate_json((rd / "config.json").read_text())
    except OSError as e:
        raise CheckpointError(f"{rd}: no config.json ({e.strerror})") from None
    state, _ = load_weights(rd / "model.safetensors")
    model = PolicyNet(cfg.model)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(
            f"{rd / 'model.safetensors'}: weights do not fit the config: {e}"
        ) from None
    return model.eval(), cfg


def load_policy(
    run_dir: str | Path,
    *,
    n_samples: int | None = None,
    smoothing_alpha: float | None = None,
    seed: int = 0,
) -> MCPolicy:
    """A trained run as a `Policy` (MC dropout mean, temporal smoothing per the run's config)."""
    model, cfg = load_model(run_dir)
    return MCPolicy(
        model,
        image_height=cfg.data.image_height,
        image_width=cfg.data.image_width,
        n_samples=n_samples or cfg.eval.mc_samples,
        smoothing_alpha=smoothing_alpha
        if smoothing_alpha is not None
        else cfg.eval.smoothing_alpha,
        seed=seed,
    )
