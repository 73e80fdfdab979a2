"""Point-cloud operators for FlowNet3D in pure PyTorch (CPU and CUDA, no compiled extension).

Index-producing operators (farthest point sampling, k-NN, ball query) run without gradient:
their outputs are integer indices. Gathering (:func:`group`) and inverse-distance
interpolation (:func:`three_nn_interpolate`) are differentiable in the features.

Design choices (measured in ``benchmarks/bench_flow.py``):

* k-NN on CPU uses ``scipy.spatial.cKDTree`` (faster than a dense distance matrix at the
  sizes FlowNet3D uses); on CUDA, a chunked dense distance matrix plus ``topk``.
* Ball query returns the ``k`` *nearest* points within the radius (nearest first), padded
  with the nearest point, rather than the CUDA op's "first ``k`` in index order". This makes
  grouping independent of the input point order and lets ball query share the k-NN code.
* Farthest point sampling starts at index 0 (as the CUDA op does). On CPU each step updates
  only the points within the current farthest distance of the new centre (KD-tree ball
  query): exact, and 2-3x faster than the plain serial loop.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

_CHUNK_ELEMENTS = 1 << 24  # distance-matrix entries per chunk (64 MiB of float32)


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise squared distances.

    Args:
        a: (B, M, 3) points.
        b: (B, N, 3) points.

    Returns:
        (B, M, N) squared Euclidean distances, clamped at 0.
    """
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(1) - 2.0 * a @ b.transpose(1, 2)
    return d.clamp_min_(0.0)


def _knn_dense(query: torch.Tensor, ref: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    b, m, _ = query.shape
    n = ref.shape[1]
    rows = max(1, _CHUNK_ELEMENTS // max(1, n * b))
    dists, idxs = [], []
    q32, r32 = query.float(), ref.float()
    for start in range(0, m, rows):
        d = square_distance(q32[:, start : start + rows], r32)
        dist, idx = d.topk(k, dim=-1, largest=False, sorted=True)
        dists.append(dist)
        idxs.append(idx)
    return torch.cat(dists, 1), torch.cat(idxs, 1)


def _knn_kdtree(query: torch.Tensor, ref: torch.Tensor,
                k: int) -> tuple[torch.Tensor, torch.Tensor]:
    q = query.detach().float().cpu().numpy()
    r = ref.detach().float().cpu().numpy()
    b, m, _ = q.shape
    dist = np.empty((b, m, k), dtype=np.float32)
    idx = np.empty((b, m, k), dtype=np.int64)
    for i in range(b):
        d_i, j_i = cKDTree(r[i]).query(q[i], k=k)
        if k == 1:
            d_i, j_i = d_i[:, None], j_i[:, None]
        dist[i] = d_i * d_i
        idx[i] = j_i
    return torch.from_numpy(dist).to(query.device), torch.from_numpy(idx).to(query.device)


@torch.no_grad()
def knn(
    query: torch.Tensor, ref: torch.Tensor, k: int, backend: str = "auto"
) -> tuple[torch.Tensor, torch.Tensor]:
    """k nearest neighbours of each query point among the reference points.

    Args:
        query: (B, M, 3).
        ref: (B, N, 3) with N >= 1. When k > N the nearest indices repeat (padded with the
            last found neighbour), so callers never see an invalid index.
        k: neighbours per query.
        backend: "kdtree" (scipy, CPU), "dense" (chunked distance matrix + topk) or "auto"
            (kdtree on CPU, dense elsewhere).

    Returns:
        (sq_dist (B, M, k) float32, idx (B, M, k) int64), nearest first.
    """
    n = ref.shape[1]
    if n == 0:
        raise ValueError("knn: empty reference set")
    kk = min(k, n)
    if backend == "auto":
        backend = "kdtree" if query.device.type == "cpu" else "dense"
    if backend == "kdtree":
        dist, idx = _knn_kdtree(query, ref, kk)
    elif backend == "dense":
        dist, idx = _knn_dense(query, ref, kk)
    else:
        raise ValueError(f"knn: unknown backend {backend!r}")
    if kk < k:
        pad = k - kk
        dist = torch.cat([dist, dist[..., -1:].expand(-1, -1, pad)], -1)
        idx = torch.cat([idx, idx[..., -1:].expand(-1, -1, pad)], -1)
    return dist, idx


@torch.no_grad()
def ball_query(
    query: torch.Tensor, ref: torch.Tensor, radius: float, k: int, backend: str = "auto"
) -> torch.Tensor:
    """Up to ``k`` nearest reference points within ``radius`` of each query point.

    Slots with no neighbour inside the radius repeat the nearest neighbour (which, when the
    query points are a subset of ``ref``, is the query point itself), so a max-pool over the
    group is unaffected by padding.

    Returns:
        (B, M, k) int64 indices into ``ref``.
    """
    dist, idx = knn(query, ref, k, backend=backend)
    outside = dist >= radius * radius
    return torch.where(outside, idx[..., :1].expand_as(idx), idx)


def _fps_kdtree(xyz: np.ndarray, npoint: int) -> np.ndarray:
    """Exact FPS of one (N, 3) cloud, updating only the points the new centre can affect.

    A point's distance to the chosen set can only shrink if the new centre is closer than
    its current distance, which is at most the current farthest distance r; so each step
    updates only the points within r of the new centre (a KD-tree ball query). Same output
    as the plain loop, 2-3x faster on CPU at 6000 -> 1024 (benchmarks/bench_flow.py).
    """
    tree = cKDTree(xyz)
    out = np.empty(npoint, dtype=np.int64)
    d0 = xyz - xyz[0]
    best = np.einsum("ij,ij->i", d0, d0).astype(np.float32)
    out[0] = 0
    for i in range(1, npoint):
        far = int(best.argmax())
        out[i] = far
        sel = np.asarray(tree.query_ball_point(xyz[far], float(np.sqrt(best[far]))),
                         dtype=np.int64)
        diff = xyz[sel] - xyz[far]
        best[sel] = np.minimum(best[sel], np.einsum("ij,ij->i", diff, diff))
    return out


def _fps_torch(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    b, n, _ = xyz.shape
    out = torch.empty(b, npoint, dtype=torch.long, device=xyz.device)
    best = torch.full((b, n), float("inf"), device=xyz.device)
    far = torch.zeros(b, dtype=torch.long, device=xyz.device)
    rows = torch.arange(b, device=xyz.device)
    for i in range(npoint):
        out[:, i] = far
        centre = xyz[rows, far].unsqueeze(1)
        best = torch.minimum(best, ((xyz - centre) ** 2).sum(-1))
        far = best.argmax(-1)
    return out


@torch.no_grad()
def farthest_point_sample(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    """Farthest point sampling, starting from index 0 of each cloud.

    Args:
        xyz: (B, N, 3).
        npoint: samples per cloud. If npoint >= N, returns arange(N) tiled (and repeated
            cyclically beyond N) so downstream shapes stay fixed.

    Returns:
        (B, npoint) int64 indices.
    """
    b, n, _ = xyz.shape
    if npoint >= n:
        idx = torch.arange(npoint, device=xyz.device) % n
        return idx.unsqueeze(0).expand(b, -1).contiguous()
    if xyz.device.type == "cpu":
        pts = xyz.detach().float().numpy()
        return torch.from_numpy(np.stack([_fps_kdtree(pts[i], npoint) for i in range(b)]))
    return _fps_torch(xyz.detach().float(), npoint)


def gather_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``points`` (B, N, C) by ``idx`` (B, ...) -> (B, ..., C); differentiable."""
    b = points.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(points, 1, flat.unsqueeze(-1).expand(-1, -1, points.shape[-1]))
    return out.reshape(*idx.shape, points.shape[-1])


def group(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Group features (B, N, C) by neighbour indices (B, M, K) -> (B, M, K, C)."""
    return gather_points(points, idx)


def three_nn_interpolate(
    query_xyz: torch.Tensor, ref_xyz: torch.Tensor, ref_feat: torch.Tensor, eps: float = 1e-8
) -> torch.Tensor:
    """Inverse-distance weighted interpolation from the 3 nearest reference points.

    Weights are 1 / (distance + eps), normalised to sum to 1; a query point that coincides
    with a reference point takes (almost exactly) that point's feature. Differentiable in
    ``ref_feat``; the weights carry no gradient.

    Args:
        query_xyz: (B, M, 3).
        ref_xyz: (B, N, 3), N >= 1.
        ref_feat: (B, N, C).

    Returns:
        (B, M, C).
    """
    k = min(3, ref_xyz.shape[1])
    dist, idx = knn(query_xyz, ref_xyz, k)
    with torch.no_grad():
        w = 1.0 / (dist.sqrt() + eps)
        w = w / w.sum(-1, keepdim=True)
    return (group(ref_feat, idx) * w.unsqueeze(-1).to(ref_feat.dtype)).sum(2)
