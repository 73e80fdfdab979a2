"""Point-cloud operators for FlowNet3D in PyTorch (CPU and CUDA) and numba (CPU sampling).

Index-producing operators (farthest point sampling, k-NN, ball query) run without gradient:
their outputs are integer indices. Gathering (:func:`group`) and inverse-distance
interpolation (:func:`three_nn_interpolate`) are differentiable in the features.

Design choices (measured in ``benchmarks/bench_flow.py``):

* k-NN on CPU sorts the reference points into xy columns
  (:class:`flowmot.flow.neighbours.Columns`, numba) about as wide as the mean spacing of
  the points: the answers of ``scipy.spatial.cKDTree.query`` (the same float64 distances,
  nearest first), in 0.5-0.7 of its time at every size a FlowNet3D pass asks (16 to
  6,000 reference points, k from 3 to 64); on CUDA, a chunked dense distance matrix plus
  ``topk``.
* Ball query returns the ``k`` *nearest* points within the radius (nearest first), padded
  with the nearest point, rather than the CUDA op's "first ``k`` in index order". This makes
  grouping independent of the input point order and lets ball query share the k-NN code.
* Farthest point sampling starts at index 0 (as the CUDA op does). On CPU it is compiled
  with numba and skips the blocks of points a new centre cannot reach (:func:`_fps_blocks`):
  exact, about 4x faster than the plain serial loop compiled alike at 6000 -> 1024.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from flowmot.flow.neighbours import Columns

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


def column_width(points: np.ndarray) -> float:
    """Width of the xy columns of a :class:`Columns` search over ``points`` (N, 3): 1.2 times
    the side of the xy area per point (the fastest of 0.5-4 m measured on FlowNet3D's
    sampled LiDAR sets, 16 to 6,000 points), at least a thousandth of the cloud's extent
    (a cloud along a line) and 1 mm."""
    lo, hi = points[:, :2].min(0), points[:, :2].max(0)
    span = hi - lo
    return float(max(1.2 * np.sqrt(span[0] * span[1] / len(points)), span.max() / 1000, 1e-3))


def _knn_columns(query: torch.Tensor, ref: torch.Tensor, k: int,
                 radius: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`knn` on CPU (``k`` at most the reference size). With a ``radius`` only the
    neighbours closer than it are searched for (the columns farther are never read); a
    slot beyond gets an infinite distance and the first slot's index, and a query with
    none inside gets its nearest point, found without the bound, in the first slot."""
    q = query.detach().float().cpu().numpy()
    r = ref.detach().float().cpu().numpy()
    b, m, _ = q.shape
    dist = np.empty((b, m, k), dtype=np.float32)
    idx = np.empty((b, m, k), dtype=np.int64)
    for i in range(b):
        columns = Columns(r[i], column_width(r[i]))
        d_i, j_i = columns.knn(q[i], k, radius)
        d_i, j_i = d_i.reshape(m, k), j_i.reshape(m, k)
        if radius is not None:
            empty = j_i[:, 0] == len(r[i])
            if empty.any():
                d_i[empty, 0], j_i[empty, 0] = columns.knn(q[i][empty], 1)
            j_i = np.where(j_i < len(r[i]), j_i, j_i[:, :1])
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
        backend: "columns" (numba xy columns, CPU), "dense" (chunked distance matrix +
            topk) or "auto" (columns on CPU, dense elsewhere).

    Returns:
        (sq_dist (B, M, k) float32, idx (B, M, k) int64), nearest first.
    """
    n = ref.shape[1]
    if n == 0:
        raise ValueError("knn: empty reference set")
    kk = min(k, n)
    if backend == "auto":
        backend = "columns" if query.device.type == "cpu" else "dense"
    if backend == "columns":
        dist, idx = _knn_columns(query, ref, kk)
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
    group is unaffected by padding. The neighbours are :func:`knn`'s (``backend`` as
    there), those at ``radius`` or beyond replaced; on CPU the search itself stops a hair
    beyond the radius.

    Returns:
        (B, M, k) int64 indices into ``ref``.
    """
    n = ref.shape[1]
    if backend == "auto":
        backend = "columns" if query.device.type == "cpu" else "dense"
    if backend == "columns" and n > 0:  # searched within a hair over the radius only
        dist, idx = _knn_columns(query, ref, min(k, n), radius * (1.0 + 1e-5))
    else:
        dist, idx = knn(query, ref, min(k, max(n, 1)), backend=backend)
    idx = torch.where(dist >= radius * radius, idx[..., :1].expand_as(idx), idx)
    if idx.shape[-1] < k:  # fewer points than k: the first slot pads
        idx = torch.cat([idx, idx[..., :1].expand(-1, -1, k - idx.shape[-1])], -1)
    return idx


_FPS_BLOCK = 32  # points per block of the CPU farthest point sampling (fastest of 8..128)


@njit(cache=True, nogil=True)
def _morton_order(xyz: np.ndarray) -> np.ndarray:  # pragma: no cover - numba
    """Order of the (N, 3) points along a Z-order curve of a 1024^3 grid over their box,
    so that runs of consecutive points are spatially compact."""
    n = xyz.shape[0]
    lo = np.empty(3, np.float32)
    span = np.empty(3, np.float32)
    for a in range(3):
        lo[a] = xyz[:, a].min()
        span[a] = max(xyz[:, a].max() - lo[a], np.float32(1e-9))
    codes = np.empty(n, np.int64)
    for j in range(n):
        code = 0
        for a in range(3):
            q = min(np.int64((xyz[j, a] - lo[a]) / span[a] * 1024.0), 1023)
            for bit in range(10):
                code |= ((q >> bit) & 1) << (3 * bit + a)
        codes[j] = code
    return np.argsort(codes, kind="mergesort")


@njit(cache=True, nogil=True)
def _fps_blocks(xyz: np.ndarray, npoint: int) -> np.ndarray:  # pragma: no cover - numba
    """Exact farthest point sampling of one (N, 3) float32 cloud, from index 0.

    The same picks as the plain loop (every point keeps its float32 squared distance to the
    chosen set; the next pick is the first point, by index, of largest distance), with work
    skipped that cannot change them: the points are cut into blocks of ``_FPS_BLOCK``
    consecutive points along a Z-order curve, each block keeps its bounding box and its
    largest distance, and a new centre updates only the blocks whose box is nearer to it
    than that largest distance (with a 1e-4 relative margin, far above float32 rounding,
    so a block whose points could change is never skipped).
    """
    n = xyz.shape[0]
    order = _morton_order(xyz)
    pts = xyz[order]
    nb = (n + _FPS_BLOCK - 1) // _FPS_BLOCK
    lo = np.empty((nb, 3), np.float32)
    hi = np.empty((nb, 3), np.float32)
    block_max = np.full(nb, np.inf, np.float32)
    block_arg = np.empty(nb, np.int64)  # original index of the block's farthest point
    for b in range(nb):
        s, e = b * _FPS_BLOCK, min(n, (b + 1) * _FPS_BLOCK)
        for a in range(3):
            lo[b, a] = pts[s:e, a].min()
            hi[b, a] = pts[s:e, a].max()
        block_arg[b] = order[s:e].min()
    best = np.full(n, np.inf, np.float32)
    out = np.empty(npoint, np.int64)
    zero, margin = np.float32(0.0), np.float32(1.0001)
    far = 0
    for i in range(npoint):
        out[i] = far
        cx, cy, cz = xyz[far, 0], xyz[far, 1], xyz[far, 2]
        top, top_arg = np.float32(-1.0), 0
        for b in range(nb):
            ex = max(lo[b, 0] - cx, cx - hi[b, 0], zero)
            ey = max(lo[b, 1] - cy, cy - hi[b, 1], zero)
            ez = max(lo[b, 2] - cz, cz - hi[b, 2], zero)
            if ex * ex + ey * ey + ez * ez <= block_max[b] * margin:
                m, arg = np.float32(-1.0), 0
                for j in range(b * _FPS_BLOCK, min(n, (b + 1) * _FPS_BLOCK)):
                    dx, dy, dz = pts[j, 0] - cx, pts[j, 1] - cy, pts[j, 2] - cz
                    d = min(best[j], dx * dx + dy * dy + dz * dz)
                    best[j] = d
                    if d > m or (d == m and order[j] < arg):
                        m, arg = d, order[j]
                block_max[b], block_arg[b] = m, arg
            if block_max[b] > top or (block_max[b] == top and block_arg[b] < top_arg):
                top, top_arg = block_max[b], block_arg[b]
        far = top_arg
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
        pts = np.ascontiguousarray(xyz.detach().float().numpy())
        return torch.from_numpy(np.stack([_fps_blocks(pts[i], npoint) for i in range(b)]))
    return _fps_torch(xyz.detach().float(), npoint)


def gather_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``points`` (B, N, C) by ``idx`` (B, ...) -> (B, ..., C); differentiable.

    One ``index_select`` on the flattened (B * N, C) rows: several times faster on CPU than
    ``torch.gather`` with the index expanded over the channels, and the same values.
    """
    b, n, c = points.shape
    flat = idx.reshape(b, -1)
    if b > 1:
        flat = flat + (torch.arange(b, device=idx.device) * n).unsqueeze(1)
    out = points.reshape(b * n, c).index_select(0, flat.reshape(-1))
    return out.reshape(*idx.shape, c)


def group(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Group features (B, N, C) by neighbour indices (B, M, K) -> (B, M, K, C)."""
    return gather_points(points, idx)


def inverse_distance_weights(sq_dist: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Weights 1 / (distance + eps) of each query's neighbours, normalised to sum to 1, from
    the squared distances :func:`knn` returns ((B, M, k) -> (B, M, k)); no gradient."""
    with torch.no_grad():
        w = 1.0 / (sq_dist.sqrt() + eps)
        return w / w.sum(-1, keepdim=True)


def interpolate(weights: torch.Tensor, idx: torch.Tensor, ref_feat: torch.Tensor) -> torch.Tensor:
    """Weighted sum of the features of each query's neighbours: ``weights`` and ``idx``
    (B, M, k), ``ref_feat`` (B, N, C) -> (B, M, C); differentiable in ``ref_feat``."""
    return (group(ref_feat, idx) * weights.unsqueeze(-1).to(ref_feat.dtype)).sum(2)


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
    return interpolate(inverse_distance_weights(dist, eps), idx, ref_feat)
