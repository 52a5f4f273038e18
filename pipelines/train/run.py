"""`run_train`: one reproducible training run from the lake into a run directory.

Run directory ``<out>/<run_id>/``: ``config.json`` (resolved), ``run.json`` (lineage),
``model.safetensors`` (the selected epoch's weights: best validation loss by default, see
``optim.select``), ``checkpoint.safetensors`` (the last epoch's model + optimiser and the best
weights so far, written each epoch; what a resume continues from), ``history.json``,
``metrics.json`` (deterministic), ``timing.json``, ``plots/*.png``.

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
from typing import Any, Literal

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor
from torch.utils.data import DataLoader

from pipelines.train.checkpoint import load_checkpoint, load_weights, save_checkpoint, save_weights
from pipelines.train.config import TrainConfig, config_hash
from pipelines.train.data import GoalMode, PolicyDataset, collate
from pipelines.train.errors import CheckpointError, ConfigError
from pipelines.train.evaluate import evaluate_model, predict_dataset
from pipelines.train.inference import MCPolicy
from pipelines.train.lake_io import read_lake_data, write_run_row
from pipelines.train.loss import class_weights, policy_loss
from pipelines.train.metrics import accuracy
from pipelines.train.model import N_CLASSES, PolicyNet, build_model
from pipelines.train.schedule import lr_at, steps_per_epoch
from pipelines.train.selection import best_index, metric_value, should_stop
from pipelines.train.warm_start import freeze_backbone, init_weights_sha256, warm_start
from pipelines.version import PIPELINE_VERSION, code_version, environment

__all__ = [
    "TrainSummary",
    "run_train",
    "load_model",
    "load_policy",
    "resolve_goal_mode",
    "epoch_batches",
    "epoch_loader",
    "train_step",
]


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
    #: epoch (0-based) whose weights are the run's model; -1 while unfinished
    selected_epoch: int = -1
    #: the run ended before optim.epochs because of optim.patience
    stopped_early: bool = False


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


def epoch_batches(n: int, batch: int, world: int, seed: int, epoch: int) -> list[np.ndarray]:
    """Epoch ``epoch``'s global batches: a seeded permutation of ``range(n)`` cut into
    ``n // batch`` batches (the remainder dropped), each trimmed to a multiple of ``world``."""
    perm = np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([seed, epoch, 7]))
    ).permutation(n)
    nb = steps_per_epoch(n, batch)
    out = [perm[i * batch : (i + 1) * batch] for i in range(nb)]
    return [b[: len(b) - len(b) % world] for b in out if len(b) >= world]


def epoch_loader(
    ds: PolicyDataset, batches: list[np.ndarray], rank: int, world: int, num_workers: int
) -> DataLoader[Any]:
    """The loader of this process's share of each global batch, in order (what training
    iterates; the benchmark times the same object)."""
    local = [b.reshape(world, -1)[rank].tolist() for b in batches]
    return DataLoader(
        ds,
        batch_sampler=local,
        num_workers=num_workers,
        collate_fn=collate,
        worker_init_fn=_worker_init,
    )


def train_step(
    model: PolicyNet,
    net: torch.nn.Module,
    opt: torch.optim.Optimizer,
    cfg: TrainConfig,
    batch: tuple[Tensor, Tensor, Tensor, Tensor],
    *,
    global_batch: int,
    n_train: int,
    step: int,
    rank: int = 0,
    world: int = 1,
    weights: tuple[Tensor, Tensor] | None = None,
) -> float:
    """One optimiser step on this process's part of a global batch; the global mean loss.
    ``weights``: per-class loss weights of the yaw and pitch heads (loss.class_weights).

    The dropout noise is drawn for the whole global batch from (seed, step) and sliced, so
    the step does not depend on how the batch is split across processes.
    """
    img, goal, yaw, pitch = batch
    o = cfg.optim
    lb = global_batch // world
    noise = [
        u[:, rank * lb : (rank + 1) * lb]
        for u in model.draw_noise(global_batch, 1, _seed_gen(cfg.seed, step, 11))
    ]
    yl, pl_ = net(img, goal if model.kind == "gc" else None, noise)
    reg = model.regulariser(n_train=n_train, length_scale=cfg.model.length_scale)
    parts = policy_loss(
        yl, pl_, yaw, pitch, reg,
        label_smoothing=o.label_smoothing, lambda_1=o.lambda_1, lambda_2=o.lambda_2,
        weights=weights,
    )  # fmt: skip
    opt.zero_grad(set_to_none=True)
    parts.total.backward()  # type: ignore[no-untyped-call]
    opt.step()
    lv = parts.total.detach().clone()
    if world > 1:
        dist.all_reduce(lv)
        lv /= world
    return float(lv)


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
    init_sha = init_weights_sha256(cfg.init.run) if cfg.init.run is not None else ""
    run_id = (
        f"{cfg.model.kind}-s{cfg.seed}-"
        + hashlib.sha256(f"{chash}{data.data_hash}{init_sha}".encode()).hexdigest()[:10]
    )
    rd = out_dir / run_id
    cfg_json = json.dumps(cfg.model_dump(mode="json"), indent=1, sort_keys=True)
    if rank == 0:
        rd.mkdir(parents=True, exist_ok=True)
        (rd / "config.json").write_text(cfg_json)

    seed = cfg.seed
    model = build_model(cfg.model, seed)
    if cfg.init.run is not None:
        warm_start(model, cfg.init.run)
        if cfg.init.freeze_backbone:
            freeze_backbone(model)
    trainable = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(trainable, lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    history: list[dict[str, Any]] = []
    start_epoch, step = 0, 0
    ckpt = rd / "checkpoint.safetensors"
    o = cfg.optim
    #: the selected epoch's weights so far (rank 0; None with select 'last': the model itself)
    best_state: dict[str, Tensor] | None = None
    if resume and ckpt.is_file():
        mstate, ostate, meta, extra = load_checkpoint(ckpt)
        if meta.get("config_hash") != chash or meta.get("data_hash") != data.data_hash:
            raise CheckpointError(
                f"{ckpt}: checkpoint is of another config or data; remove it or use a new --out"
            )
        if o.select != "last" and "best" not in extra:
            raise CheckpointError(f"{ckpt}: checkpoint lacks the best epoch's weights")
        model.load_state_dict(mstate)
        opt.load_state_dict(ostate)
        torch.set_rng_state(meta_rng(meta))
        start_epoch, step, history = (
            int(meta["epoch"]) + 1,
            int(meta["step"]),
            list(meta["history"]),
        )
        best_state = extra.get("best")
    resumed_from = start_epoch
    stopped = should_stop(history, o.select, o.patience)  # every rank reads the same history

    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, broadcast_buffers=False)
    train_ds = PolicyDataset(data.train, cfg.data, cfg.augment, seed=seed, goal_mode=mode)
    val_ds = PolicyDataset(data.val, cfg.data, None, seed=seed, goal_mode=mode, epoch_offset=0)
    n_train = len(data.train)
    yaw_seen = data.train.yaw_idx  # as the loss sees them: mirrored half the time with hflip
    if cfg.augment.enabled and cfg.augment.hflip:
        yaw_seen = np.r_[yaw_seen, N_CLASSES - 1 - yaw_seen]
    loss_weights = (
        (
            class_weights(yaw_seen, N_CLASSES, o.class_balance),
            class_weights(data.train.pitch_idx, N_CLASSES, o.class_balance),
        )
        if o.class_balance > 0
        else None
    )
    images, train_time = 0, 0.0
    total_steps = o.epochs * steps_per_epoch(len(train_ds), o.batch_size)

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
        for epoch in range(start_epoch, o.epochs if not stopped else start_epoch):
            train_ds.set_epoch(epoch)
            batches = epoch_batches(len(train_ds), o.batch_size, world, seed, epoch)
            loader = epoch_loader(train_ds, batches, rank, world, cfg.data.num_workers)
            model.train()
            if cfg.init.freeze_backbone:
                model.backbone.eval()  # its batch-norm statistics are held too
            losses = []
            t0 = time.perf_counter()
            for batch, gb in zip(loader, batches, strict=True):
                for group in opt.param_groups:
                    group["lr"] = lr_at(o, step, total_steps)
                losses.append(
                    train_step(
                        model,
                        net,
                        opt,
                        cfg,
                        batch,
                        global_batch=len(gb),
                        n_train=n_train,
                        step=step,
                        rank=rank,
                        world=world,
                        weights=loss_weights,
                    )  # fmt: skip
                )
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
                bi = best_index(history, o.select)
                if o.select != "last" and bi == len(history) - 1:
                    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                best_ep = history[bi]["epoch"]
                save_checkpoint(
                    ckpt, model.state_dict(), opt.state_dict(),
                    {"epoch": epoch, "step": step, "history": history, "config_hash": chash,
                     "data_hash": data.data_hash, "torch_rng": torch.get_rng_state().tolist(),
                     "best_epoch": best_ep},
                    extra={"best": best_state} if best_state is not None else None,
                )  # fmt: skip
                stopped = should_stop(history, o.select, o.patience)
            if world > 1:
                flag = torch.tensor([int(stopped)])
                dist.broadcast(flag, 0)
                stopped = bool(flag.item())
            if bar and task is not None:
                bar.update(task, advance=1)
            if stopped or (stop_after_epoch is not None and epoch + 1 >= stop_after_epoch):
                break
    finally:
        if bar:
            bar.stop()

    finished = stopped or epoch + 1 >= o.epochs
    ips = images / train_time if train_time > 0 else 0.0
    weights = rd / "model.safetensors"
    metrics: dict[str, Any] = {}
    selected = -1
    if rank == 0 and finished:
        bi = best_index(history, o.select)
        selected = int(history[bi]["epoch"])
        if best_state is not None:
            model.load_state_dict(best_state)  # the selected epoch's weights from here on
        selection = {
            "epoch": selected, "metric": o.select, "value": metric_value(history[bi], o.select),
            "last_epoch": int(history[-1]["epoch"]), "stopped_early": stopped,
            "patience": o.patience,
        }  # fmt: skip
        meta = {"run_id": run_id, "config": cfg.model_dump(mode="json"), "epoch": selected}
        save_weights(weights, model.state_dict(), meta)
        metrics = evaluate_model(model, val_ds, cfg)
        metrics.update(
            history=history, dropout_p=model.dropout_p(), n_train=n_train, n_val=len(data.val),
            split_id=data.split_id, goal_source=mode, selection=selection,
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
            "world_size": world, "weights_sha256": _sha256(weights), "selected_epoch": selected,
            "select": o.select, "epochs_run": len(history), "stopped_early": stopped,
            "environment": environment(), "init_run": cfg.init.run, "init_weights_sha256": init_sha,
        }  # fmt: skip
        (rd / "run.json").write_text(json.dumps(info, indent=1, sort_keys=True))
        from pipelines.train.plots import plot_evaluation, plot_history

        plot_history(history, rd / "plots" / "training_curves.png", selected_epoch=selected)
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
        selected_epoch=selected,
        stopped_early=stopped and finished,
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


def load_model(
    run_dir: str | Path, *, which: Literal["selected", "last"] = "selected"
) -> tuple[PolicyNet, TrainConfig]:
    """The trained network (eval mode) and its resolved config, loaded without unpickling.

    ``which``: 'selected' is the run's model (``model.safetensors``, the epoch chosen by
    ``optim.select``); 'last' is the last trained epoch's weights from the checkpoint.
    """
    rd = Path(run_dir)
    try:
        cfg = TrainConfig.model_validate_json((rd / "config.json").read_text())
    except OSError as e:
        raise CheckpointError(f"{rd}: no config.json ({e.strerror})") from None
    if which == "last":
        path = rd / "checkpoint.safetensors"
        state = load_checkpoint(path)[0]
    else:
        path = rd / "model.safetensors"
        state, _ = load_weights(path)
    model = PolicyNet(cfg.model)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the config: {e}") from None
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
