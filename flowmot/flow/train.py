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
from dataclasses import asdict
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
from flowmot.flow.train_config import TrainConfig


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


#: TrainConfig fields passed on to the training set as they are (the augmentation and the
#: loss weights; FlowPairDataset takes the same names).
_DATASET_FIELDS = ("moving_weight", "ego_yaw_deg", "ego_compensation", "ego_noise_m",
                   "ego_noise_deg", "identity_prob", "range_noise_m", "beam_dropout")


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
    run = _Training(data_root, out, cfg, split, init, log, progress)
    run.start_processes(device)
    if resume is not None:
        run.resume_model(resume, requested or {})
    elif init is not None:
        run.fine_tune_model(init)
    else:
        run.new_model()
    for step in (run.build_datasets, run.build_optimizer):
        step()
    for epoch in range(run.start_epoch, run.cfg.epochs):
        run.save(epoch, run.train_epoch(epoch))
    run.finish()
    return run.payload


class _Training:
    """The steps of :func:`train`, in the order it runs them, sharing their state."""

    def __init__(self, data_root: str | Path | Sequence[str | Path], out: str | Path,
                 cfg: TrainConfig, split: str | None, init: str | Path | None, log: Any,
                 progress: bool) -> None:
        self.data_root, self.out, self.cfg, self.split = data_root, out, cfg, split
        self.init, self.log, self.progress = init, log, progress
        self.start_epoch, self.history = 0, []
        self.state: dict | None = None  # the checkpoint resumed from
        self.payload: dict = {}
        self.commit = git_commit()  # the code that starts (or resumes) the run

    def start_processes(self, device: str) -> None:
        """This process's rank among ``WORLD_SIZE`` (DDP's process group) and its device."""
        self.rank, self.world = _dist_info()
        if device == "cuda" and not torch.cuda.is_available():
            self.log("CUDA is not available; training on CPU")
            device = "cpu"
        if self.world > 1:
            import torch.distributed as dist

            dist.init_process_group("nccl" if device == "cuda" else "gloo")
            if device == "cuda":
                torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        self.dev = (torch.device(device, torch.cuda.current_device()) if device == "cuda"
                    else torch.device("cpu"))

    def resume_model(self, resume: str | Path, requested: Mapping[str, Any]) -> None:
        """The model, settings and history of an interrupted run, to continue it exactly."""
        state = load_checkpoint(resume)
        if "optimizer" not in state:
            raise InputError("checkpoint has no optimizer state; cannot resume", resume)
        self.cfg = TrainConfig(**state["train_config"])
        self.split = state.get("split", "train") if self.split is None else self.split
        check_resume(state, resume, {**requested, "split": self.split,
                                     "data": _root_names(self.data_root)})
        self.model = model_from_checkpoint(state, resume)
        self.start_epoch, self.history = int(state["epoch"]), list(state.get("history", []))
        if self.start_epoch >= self.cfg.epochs:
            raise InputError(f"the checkpoint already holds all {self.cfg.epochs} epochs of "
                             "its run; nothing to resume", resume)
        self.state = state

    def fine_tune_model(self, init: str | Path) -> None:
        """The weights and model config of ``init``, to fine-tune."""
        init_state = load_checkpoint(init)
        if init_state.get("train_config", {}).get("ego_compensation") and \
                not self.cfg.ego_compensation:
            raise InputError("this checkpoint predicts the residual flow after ego "
                             "compensation; fine-tune it with --ego-compensation", init)
        self.model = model_from_checkpoint(init_state, init)

    def new_model(self) -> None:
        """A freshly initialised model of the named size (seeded)."""
        torch.manual_seed(self.cfg.seed)
        self.model = FlowNet3D(model_config(self.cfg.model, self.cfg.radius_scale))

    def build_datasets(self) -> None:
        """The pooled training pairs and (rank 0) the first root's val pairs."""
        cfg = self.cfg
        self.model.to(self.dev)
        self.split = "train" if self.split is None else self.split
        roots = ([self.data_root] if isinstance(self.data_root, str | Path)
                 else list(self.data_root))
        if not roots:
            raise InputError("no data root given")
        self.roots = roots
        files = [f for root in roots for f in pair_files(root, self.split)]
        if cfg.max_pairs > 0:
            files = files[: cfg.max_pairs]
        self.train_set = FlowPairDataset(files, cfg.n_points, augment=cfg.augment, seed=cfg.seed,
                                         **{k: getattr(cfg, k) for k in _DATASET_FIELDS})
        self.val_set = None
        if cfg.val_pairs > 0 and self.rank == 0:
            val_files = _first_val_split(roots)
            if val_files:
                self.val_set = FlowPairDataset(val_files[: cfg.val_pairs], cfg.n_points,
                                               seed=cfg.seed,
                                               ego_compensation=cfg.ego_compensation)
            else:
                self.log("no val split: skipping validation")

    def build_optimizer(self) -> None:
        """Adam, the staircase schedule, the AMP scaler and (several ranks) the DDP wrapper."""
        cfg, model = self.cfg, self.model
        self.opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.StepLR(self.opt, cfg.lr_step_epochs, cfg.lr_gamma)
        if self.state is not None:
            self.opt.load_state_dict(self.state["optimizer"])
            self.sched.load_state_dict(self.state["scheduler"])
        self.use_amp = cfg.amp and self.dev.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp)
        self.net = model
        if self.world > 1:
            self.net = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[self.dev.index] if self.dev.type == "cuda" else None)

    def train_epoch(self, epoch: int) -> dict:
        """One epoch over this rank's share of the shuffled pairs; its history record."""
        cfg, t0 = self.cfg, time.perf_counter()
        self.model.train()
        self.train_set.set_epoch(epoch)
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(self.train_set))
        order = order[self.rank::self.world]
        n_batches = max(1, len(order) // cfg.batch_size)
        losses = []
        bar = tqdm(range(n_batches), desc=f"epoch {epoch + 1}/{cfg.epochs}",
                   disable=self.rank != 0 or not self.progress, leave=False)
        for b in bar:
            batch = [self.train_set[int(i)]
                     for i in order[b * cfg.batch_size : (b + 1) * cfg.batch_size]]
            losses.append(self._step(batch))
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
        self.sched.step()
        record = {
            "epoch": epoch + 1,
            "train_loss": float(np.mean(losses)),
            "lr": self.opt.param_groups[0]["lr"],
            "seconds": time.perf_counter() - t0,
            "pairs_per_s": n_batches * cfg.batch_size * self.world / (time.perf_counter() - t0),
            "batch_losses": losses,
        }
        if self.val_set is not None:
            record["val"] = evaluate_model(self.model, self.val_set, self.dev)
        self.history.append(record)
        return record

    def _step(self, batch: list) -> float:
        """One optimiser step on a batch; its loss."""
        cfg, net = self.cfg, self.net
        p1, p2, gt, weight = (torch.stack(x).to(self.dev) for x in zip(*batch, strict=True))
        with torch.autocast("cuda", enabled=self.use_amp):
            pred = net(p1, p2)
            if cfg.self_supervised:
                loss = self_supervised_loss(net, p1, p2, pred.float())
            else:
                loss = supervised_loss(pred.float(), gt, cfg.loss, cfg.huber_delta, mask=weight)
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.step(self.opt)
        self.scaler.update()
        return float(loss.detach())

    def save(self, epoch: int, record: dict) -> None:
        """Rank 0: the checkpoint of this epoch (weights, optimiser, payload) and a log line."""
        if self.rank != 0:
            return
        roots = self.roots
        self.payload = {
            "model_config": self.model.config.to_dict(),
            "train_config": asdict(self.cfg),
            "epoch": epoch + 1,
            "git_commit": self.commit,
            "history": self.history,
            "data_root": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
            "split": self.split,
            "init": None if self.init is None else str(self.init),
        }
        save_checkpoint(self.out, {**self.payload, "state_dict": self.model.state_dict(),
                                   "optimizer": self.opt.state_dict(),
                                   "scheduler": self.sched.state_dict()})
        msg = f"epoch {epoch + 1}/{self.cfg.epochs} loss {record['train_loss']:.4f}"
        if "val" in record:
            v = record["val"]
            msg += f" | val EPE3D all {v['all']['EPE3D']:.4f}"
            if not math.isnan(v["moving"]["EPE3D"]):
                msg += f" moving {v['moving']['EPE3D']:.4f}"
        self.log(msg + f" | {record['pairs_per_s']:.2f} pairs/s")

    def finish(self) -> None:
        """Every rank waits for the others, then leaves the process group."""
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()
            dist.destroy_process_group()
