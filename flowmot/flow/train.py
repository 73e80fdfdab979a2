"""Training loop for FlowNet3D: checkpoints every epoch, exact resume, validation, DDP.

Adam with a staircase schedule (x ``lr_gamma`` every ``lr_step_epochs``), supervised Huber
loss by default (``self_supervised=True`` switches to NN + cycle + smoothness, see
:mod:`flowmot.flow.losses`). CUDA with mixed precision when asked and available. Several
GPUs or machines: start with ``torchrun --nproc_per_node=K -m flowmot train-flow ...``; each
rank takes every K-th pair of the epoch's shuffled order, gradients are averaged by
``DistributedDataParallel``, and rank 0 validates and writes checkpoints.

Reproducibility: the epoch's order and each pair's sampling/augmentation depend only on
``(seed, epoch, index)`` and the forward pass has no randomness, so a run resumed from the
checkpoint of epoch k continues the same loss curve.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from flowmot.errors import InputError
from flowmot.flow.checkpoint import (
    git_commit,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from flowmot.flow.data import FlowPairDataset, pair_files, sample_indices
from flowmot.flow.losses import self_supervised_loss, supervised_loss
from flowmot.flow.metrics import SplitMetrics
from flowmot.flow.model import FlowNet3D, FlowNet3DConfig, small_config


@dataclass
class TrainConfig:
    """Training hyper-parameters (stored in every checkpoint)."""

    epochs: int = 20
    batch_size: int = 8
    lr: float = 1e-3
    lr_step_epochs: int = 10
    lr_gamma: float = 0.7
    weight_decay: float = 1e-4
    n_points: int = 2048  # per frame, sampled at random
    loss: str = "huber"
    huber_delta: float = 1.0  # [m]
    moving_weight: float = 1.0  # loss weight of world-moving points (static points: 1)
    ego_yaw_deg: float = 0.0  # extra frame-2 turn on half the pairs (augmentation; 0: off)
    ego_compensation: bool = False  # pc1 moved by the ego pose first; the net learns the residual
    ego_noise_m: float = 0.0  # augmentation: registration error (xy sigma) of the compensation
    ego_noise_deg: float = 0.0  # ... and its yaw sigma
    identity_prob: float = 0.0  # augmentation: share of pairs that are a scan against itself
    range_noise_m: float = 0.0  # augmentation: frame-2 range noise, sigma up to this
    beam_dropout: float = 0.0  # augmentation: frame-2 elevation bands dropped, up to this share
    self_supervised: bool = False
    augment: bool = True
    seed: int = 0
    model: str = "small"  # "full" (published table) or "small" (see model.small_config)
    radius_scale: float = 1.0  # multiplies every ball-query radius of the named model
    val_pairs: int = 32  # pairs of the val split scored after each epoch (0: none)
    max_pairs: int = 0  # use only the first max_pairs training pairs (0: all)
    amp: bool = True  # mixed precision on CUDA
    num_workers: int = 0


def model_config(name: str, radius_scale: float = 1.0) -> FlowNet3DConfig:
    """Named model configurations, with ball-query radii scaled by ``radius_scale``."""
    if name == "full":
        return small_config(width=1.0, radius_scale=radius_scale)
    if name == "small":
        return small_config(radius_scale=radius_scale)
    if name == "tiny":  # for tests only
        return small_config(width=0.25, npoint_scale=1 / 16, radius_scale=radius_scale)
    raise InputError(f"unknown model '{name}' (full, small, tiny)")


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def evaluate_model(
    model: FlowNet3D, dataset: FlowPairDataset, device: torch.device, max_pairs: int = 0
) -> dict:
    """All/moving/static metrics of the model on sampled points of a dataset's pairs."""
    model.eval()
    acc = SplitMetrics()
    n = len(dataset) if max_pairs <= 0 else min(max_pairs, len(dataset))
    with torch.no_grad():
        for i in range(n):
            item = dataset.prepared(i)
            rng = np.random.default_rng([dataset.seed, 7919, i])
            i1 = sample_indices(len(item.pc1), dataset.n_points, rng)
            i2 = sample_indices(len(item.pc2), dataset.n_points, rng)
            p1 = torch.from_numpy(item.pc1[i1]).unsqueeze(0).to(device)
            p2 = torch.from_numpy(item.pc2[i2]).unsqueeze(0).to(device)
            pred = model(p1, p2)[0].float().cpu().numpy()
            acc.add(pred, item.flow[i1], None if item.moving is None else item.moving[i1])
    return acc.as_dict()


def _first_val_split(roots: list[str | Path]) -> list[Path]:
    """The val pairs of the first root that has any (empty when none has)."""
    for root in roots:
        try:
            files = pair_files(root, "val")
        except InputError:
            continue
        if files:
            return files
    return []


def _root_names(data_root: str | Path | Sequence[str | Path]) -> str | list[str]:
    """The data root(s) as a checkpoint stores them (``data_root``)."""
    roots = [data_root] if isinstance(data_root, str | Path) else list(data_root)
    return str(roots[0]) if len(roots) == 1 else [str(r) for r in roots]


def check_resume(state: Mapping[str, Any], path: str | Path,
                 requested: Mapping[str, Any]) -> None:
    """Refuse to resume with settings other than the checkpoint's.

    Resuming continues a run exactly, so a different ``--lr``, ``--model``,
    ``--seed``, ``--data`` (compared as resolved paths), ... would be silently
    replaced by the stored value; instead each mismatch is named.

    Raises:
        InputError: naming the checkpoint and every mismatching setting.
    """
    stored = dict(state.get("train_config", {}))
    stored["split"] = state.get("split", requested.get("split"))
    stored["data"] = state.get("data_root", requested.get("data"))

    def same(key: str, a: Any, b: Any) -> bool:
        if key == "data":
            paths = [[a] if isinstance(a, str) else list(a), [b] if isinstance(b, str) else list(b)]
            return [Path(x).resolve() for x in paths[0]] == [Path(x).resolve() for x in paths[1]]
        return a == b

    diffs = [f"{key} {stored[key]!r} (asked {value!r})" for key, value in requested.items()
             if key in stored and not same(key, stored[key], value)]
    if diffs:
        raise InputError("--resume continues a run with its own settings; the checkpoint has "
                         + ", ".join(diffs) + ": drop those flags or start a new run", path)


def train(
    data_root: str | Path | Sequence[str | Path],
    out: str | Path,
    cfg: TrainConfig,
    device: str = "cpu",
    split: str | None = "train",
    init: str | Path | None = None,
    resume: str | Path | None = None,
    log=print,
    progress: bool = True,
    requested: Mapping[str, Any] | None = None,
) -> dict:
    """Train (or resume, or fine-tune) and write a checkpoint after every epoch.

    Args:
        data_root: root holding ``scene_flow/`` and ``splits/``, or several roots (their
            training pairs are pooled; validation uses the first root that has a val split).
        out: checkpoint path written after each epoch (atomically).
        cfg: hyper-parameters; ignored in favour of the stored ones when resuming.
        device: "cpu" or "cuda" (falls back to CPU with a message when CUDA is absent).
        init: checkpoint whose weights (and model config) start a fine-tuning run; an
            ego-compensated one needs ``cfg.ego_compensation`` (its output is a residual).
        resume: checkpoint of an interrupted run to continue exactly.
        progress: show a progress bar per epoch (rank 0 only).
        requested: with ``resume``, the settings the user asked for explicitly
            (TrainConfig field names, plus ``data`` and ``split``); each must equal
            the checkpoint's (:func:`check_resume`), never silently replaced.

    Returns:
        The last checkpoint's payload (without weights): epoch, history, configs.
    """
    rank, world = _dist_info()
    if device == "cuda" and not torch.cuda.is_available():
        log("CUDA is not available; training on CPU")
        device = "cpu"
    if world > 1:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device == "cuda" else "gloo")
        if device == "cuda":
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dev = (
        torch.device(device, torch.cuda.current_device())
        if device == "cuda"
        else torch.device("cpu")
    )

    start_epoch, history = 0, []
    state = None
    if resume is not None:
        state = load_checkpoint(resume)
        if "optimizer" not in state:
            raise InputError("checkpoint has no optimizer state; cannot resume", resume)
        cfg = TrainConfig(**state["train_config"])
        split = state.get("split", "train") if split is None else split
        check_resume(state, resume, {**(requested or {}), "split": split,
                                     "data": _root_names(data_root)})
        model = model_from_checkpoint(state, resume)
        start_epoch, history = int(state["epoch"]), list(state.get("history", []))
        if start_epoch >= cfg.epochs:
            raise InputError(f"the checkpoint already holds all {cfg.epochs} epochs of its "
                             "run; nothing to resume", resume)
    elif init is not None:
        init_state = load_checkpoint(init)
        if init_state.get("train_config", {}).get("ego_compensation") and \
                not cfg.ego_compensation:
            raise InputError("this checkpoint predicts the residual flow after ego "
                             "compensation; fine-tune it with --ego-compensation", init)
        model = model_from_checkpoint(init_state, init)
    else:
        torch.manual_seed(cfg.seed)
        model = FlowNet3D(model_config(cfg.model, cfg.radius_scale))
    model.to(dev)
    split = "train" if split is None else split

    roots = [data_root] if isinstance(data_root, str | Path) else list(data_root)
    if not roots:
        raise InputError("no data root given")
    files = [f for root in roots for f in pair_files(root, split)]
    if cfg.max_pairs > 0:
        files = files[: cfg.max_pairs]
    train_set = FlowPairDataset(
        files,
        cfg.n_points,
        augment=cfg.augment,
        seed=cfg.seed,
        moving_weight=cfg.moving_weight,
        ego_yaw_deg=cfg.ego_yaw_deg,
        ego_compensation=cfg.ego_compensation,
        ego_noise_m=cfg.ego_noise_m,
        ego_noise_deg=cfg.ego_noise_deg,
        identity_prob=cfg.identity_prob,
        range_noise_m=cfg.range_noise_m,
        beam_dropout=cfg.beam_dropout,
    )
    val_set = None
    if cfg.val_pairs > 0 and rank == 0:
        val_files = _first_val_split(roots)
        if val_files:
            val_set = FlowPairDataset(val_files[: cfg.val_pairs], cfg.n_points, seed=cfg.seed,
                                      ego_compensation=cfg.ego_compensation)
        else:
            log("no val split: skipping validation")

    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, cfg.lr_step_epochs, cfg.lr_gamma)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
    use_amp = cfg.amp and dev.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dev.index] if dev.type == "cuda" else None
        )

    payload: dict = {}
    commit = git_commit()  # the code that starts (or resumes) the run
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        model.train()
        train_set.set_epoch(epoch)
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(train_set))
        order = order[rank::world]
        n_batches = max(1, len(order) // cfg.batch_size)
        losses = []
        bar = tqdm(
            range(n_batches),
            desc=f"epoch {epoch + 1}/{cfg.epochs}",
            disable=rank != 0 or not progress,
            leave=False,
        )
        for b in bar:
            batch = [
                train_set[int(i)] for i in order[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            ]
            p1, p2, gt, weight = (torch.stack(x).to(dev) for x in zip(*batch, strict=True))
            with torch.autocast("cuda", enabled=use_amp):
                pred = net(p1, p2)
                if cfg.self_supervised:
                    loss = self_supervised_loss(net, p1, p2, pred.float())
                else:
                    loss = supervised_loss(pred.float(), gt, cfg.loss, cfg.huber_delta, mask=weight)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
        sched.step()
        record = {
            "epoch": epoch + 1,
            "train_loss": float(np.mean(losses)),
            "lr": opt.param_groups[0]["lr"],
            "seconds": time.perf_counter() - t0,
            "pairs_per_s": n_batches * cfg.batch_size * world / (time.perf_counter() - t0),
            "batch_losses": losses,
        }
        if val_set is not None:
            record["val"] = evaluate_model(model, val_set, dev)
        history.append(record)
        if rank == 0:
            payload = {
                "model_config": model.config.to_dict(),
                "train_config": asdict(cfg),
                "epoch": epoch + 1,
                "git_commit": commit,
                "history": history,
                "data_root": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
                "split": split,
                "init": None if init is None else str(init),
            }
            save_checkpoint(
                out,
                {
                    **payload,
                    "state_dict": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "scheduler": sched.state_dict(),
                },
            )
            msg = f"epoch {epoch + 1}/{cfg.epochs} loss {record['train_loss']:.4f}"
            if "val" in record:
                v = record["val"]
                msg += f" | val EPE3D all {v['all']['EPE3D']:.4f}"
                if not math.isnan(v["moving"]["EPE3D"]):
                    msg += f" moving {v['moving']['EPE3D']:.4f}"
            log(msg + f" | {record['pairs_per_s']:.2f} pairs/s")
    if world > 1:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()
    return payload
