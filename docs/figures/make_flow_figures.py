"""Figures for docs/flow.md: training curve of a checkpoint, and a bird's-eye view of flow.

Run: ``python docs/figures/make_flow_figures.py --checkpoint CKPT --data ROOT``.
Writes ``docs/figures/flow_training.png`` and ``docs/figures/flow_bev.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowmot.flow.checkpoint import load_checkpoint  # noqa: E402
from flowmot.flow.data import load_pair, pair_files, prepare_pair  # noqa: E402
from flowmot.flow.estimators import make_estimator  # noqa: E402
from flowmot.viz import save_figure  # noqa: E402

HERE = Path(__file__).resolve().parent


def training_curve(ckpt_path: str, out: Path) -> None:
    hist = load_checkpoint(ckpt_path)["history"]
    losses = np.concatenate([h["batch_losses"] for h in hist])
    steps_per_epoch = len(hist[0]["batch_losses"])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(np.arange(len(losses)) / steps_per_epoch, losses, lw=0.5, alpha=0.5)
    k = max(1, steps_per_epoch // 4)
    ax[0].plot((np.arange(len(losses) - k + 1) + k / 2) / steps_per_epoch,
               np.convolve(losses, np.ones(k) / k, "valid"), lw=1.5)
    ax[0].set(xlabel="epoch", ylabel="Huber loss", title="training loss")
    ep = [h["epoch"] for h in hist if "val" in h]
    for subset in ("all", "moving", "static"):
        ax[1].plot(ep, [h["val"][subset]["EPE3D"] for h in hist if "val" in h], "o-",
                   label=subset, ms=3)
    ax[1].set(xlabel="epoch", ylabel="EPE3D [m]", title="validation EPE3D (sampled points)")
    ax[1].legend()
    fig.tight_layout()
    save_figure(fig, out, dpi=120)


def bev(ckpt_path: str, root: str, out: Path, pair_index: int = 0) -> None:
    item = prepare_pair(load_pair(pair_files(root, "val")[pair_index]))
    preds = {"ground truth": item.flow,
             "FlowNet3D": make_estimator("flownet3d", ckpt_path).estimate(item.pc1, item.pc2),
             "nn": make_estimator("nn").estimate(item.pc1, item.pc2)}
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5), sharex=True, sharey=True)
    sel = np.random.default_rng(0).choice(len(item.pc1), min(1500, len(item.pc1)), False)
    for ax, (name, f) in zip(axes, preds.items(), strict=True):
        ax.scatter(item.pc2[:, 0], item.pc2[:, 1], s=0.3, c="0.7")
        p = item.pc1[sel]
        col = np.where(item.moving[sel], "tab:red", "tab:blue")
        ax.quiver(p[:, 0], p[:, 1], f[sel, 0], f[sel, 1], color=col, angles="xy",
                  scale_units="xy", scale=1, width=0.002)
        ax.set(title=f"{name} (red: moving points)", xlabel="x [m] (LiDAR)", aspect="equal",
               xlim=(0, 50), ylim=(-25, 25))
    axes[0].set_ylabel("y [m]")
    fig.tight_layout()
    save_figure(fig, out, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    args = ap.parse_args()
    training_curve(args.checkpoint, HERE / "flow_training.png")
    bev(args.checkpoint, args.data, HERE / "flow_bev.png")


if __name__ == "__main__":
    main()
