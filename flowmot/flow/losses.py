"""Training losses for FlowNet3D.

Supervised (default): Huber on the per-point end-point error ``e = ||pred - gt||``
(quadratic for e < delta, linear beyond), as the FlowNet3D paper states; "l2" is the
released code's ``mean(e^2 / 2)``, "epe" is the mean of e. Self-supervised, for data without
ground truth (e.g. real KITTI), after "Just Go with the Flow" (Mittal et al. 2020) plus a
smoothness term: nearest-neighbour distance of the warped frame-1 points to frame 2,
cycle consistency (the flow predicted back from the warped points cancels the forward
flow), and k-NN flow smoothness within frame 1.
"""

from __future__ import annotations

import torch

from flowmot.flow import ops


def supervised_loss(pred: torch.Tensor, gt: torch.Tensor, kind: str = "huber",
                    delta: float = 1.0, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean per-point loss between predicted and true flow, (B, N, 3) each.

    Args:
        kind: "huber", "l2" or "epe" (see module docstring).
        delta: Huber transition [m].
        mask: optional (B, N) bool/float weights (e.g. valid points).
    """
    err = (pred - gt).float().norm(dim=-1)
    if kind == "huber":
        per_point = torch.where(err < delta, 0.5 * err * err, delta * (err - 0.5 * delta))
    elif kind == "l2":
        per_point = 0.5 * err * err
    elif kind == "epe":
        per_point = err
    else:
        raise ValueError(f"unknown loss {kind!r}")
    if mask is None:
        return per_point.mean()
    w = mask.float()
    return (per_point * w).sum() / w.sum().clamp_min(1.0)


def nearest_neighbour_loss(warped: torch.Tensor, pos2: torch.Tensor) -> torch.Tensor:
    """Mean distance from each warped frame-1 point to its nearest frame-2 point."""
    _, idx = ops.knn(warped, pos2, 1)
    nearest = ops.gather_points(pos2, idx[..., 0])
    return (warped - nearest).norm(dim=-1).mean()


def smoothness_loss(pos1: torch.Tensor, pred: torch.Tensor, k: int = 8) -> torch.Tensor:
    """Mean distance between a point's flow and its k nearest frame-1 neighbours' flows."""
    _, idx = ops.knn(pos1, pos1, k + 1)
    neigh = ops.group(pred, idx[..., 1:])
    return (neigh - pred.unsqueeze(2)).norm(dim=-1).mean()


def self_supervised_loss(model, pos1: torch.Tensor, pos2: torch.Tensor, pred: torch.Tensor,
                         w_nn: float = 1.0, w_cycle: float = 1.0,
                         w_smooth: float = 0.5) -> torch.Tensor:
    """NN + cycle-consistency + smoothness loss; runs ``model`` once more for the backward flow."""
    warped = pos1 + pred
    loss = w_nn * nearest_neighbour_loss(warped, pos2)
    if w_cycle:
        back = model(warped, pos1)
        loss = loss + w_cycle * (pred + back).norm(dim=-1).mean()
    if w_smooth:
        loss = loss + w_smooth * smoothness_loss(pos1, pred)
    return loss
