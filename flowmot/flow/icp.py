"""A training-free scene-flow estimator in the spirit of ICP-Flow (Lin & Caesar, CVPR 2024).

1. **Ego motion** from :class:`flowmot.flow.odometry.Odometry`: the rigid ``T_ego`` with
   ``T_ego p1 ~ p2`` for static points, as KISS-ICP odometry when the pair continues the
   previous call's (constant-velocity start, local voxel map, adaptive threshold; one
   registration) or follows it after a gap (pairs served from a flow cache), per pair
   otherwise (flagged in :attr:`IcpFlowEstimator.last_ego_status`).
   The same class serves the ego-compensated FlowNet3D and the label-free real-data
   checks (``flowmot.flow.realcheck``).
2. **Ground removal** (``remove_ground=True``, :func:`flowmot.preprocess.ground_mask`): ground
   points get the ego flow and are not clustered. Off in the registered ``icp``: FlowMOT's
   tracker and ``eval-flow`` already pass non-ground clouds (docs/architecture.md's seam),
   and a second segmentation of a ground-free cloud would label object bottoms as ground.
3. **Clustering** of the ego-compensated non-ground pc1 points (DBSCAN,
   :func:`dbscan_labels`, on a voxel-downsampled copy, labels spread back to every point).
4. **Per cluster**: a *histogram-based initial translation* (the mode of the 2-D histogram
   of displacements from cluster points to nearby pc2 points), refined by a few rigid
   point-to-point ICP iterations against pc2; the cluster keeps the rigid flow only if it
   explains pc2 clearly better than the static (ego-only) hypothesis.
5. Everything else (noise points, static clusters) gets the ego flow.

Bad input never raises: fewer than ``MIN_POINTS`` finite points (the base class), identical
clouds, or a
registration that does not converge (absurd pose, or worse than no motion) give zero or
ego flow, and :attr:`IcpFlowEstimator.last_status` says which (the base class already
drops NaN/inf rows with a warning).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from flowmot.flow.base import Estimator, same_cloud
from flowmot.flow.neighbours import (  # noqa: F401  (MAX_COLUMNS: public here too)
    MAX_COLUMNS,
    Columns,
    _first_within_height,
    column_bounds,
)
from flowmot.flow.odometry import (  # noqa: F401  (register_pair, ego_pose: public here too)
    Odometry,
    OdometrySettings,
    _transform,
    cloud_columns,
    ego_pose,
    register_pair,
)


@dataclass(frozen=True)
class IcpSettings:
    """Tuning of :class:`IcpFlowEstimator` (metres unless stated)."""

    cluster_voxel: float = 0.3    # DBSCAN runs on one point per voxel of this size
    cluster_eps: float = 0.75
    cluster_min_points: int = 8   # on the voxelised points
    search_radius: float = 4.0    # residual object motion searched per frame (40 m/s at 10 Hz)
    hist_bin: float = 0.2
    inlier_distance: float = 0.25
    truncate: float = 1.0         # distances are clipped here when hypotheses are compared
    static_fit: float = 0.05      # clusters whose static fit is this good stay static
    min_gain: float = 0.03        # rigid must beat static by this (mean clipped distance) ...
    max_ratio: float = 0.6        # ... and by this factor
    min_motion: float = 0.1       # slower clusters (m a frame) keep the ego flow
    min_fresh: float = 0.3        # share of a moved cluster landing on unexplained pc2 points
    icp_iterations: int = 8
    peaks: int = 3                # histogram modes tried per cluster
    max_cluster_points: int = 128  # points per cluster used for matching (random subset)
    max_candidates: int = 768      # pc2 points per cluster in the displacement histogram
    max_cluster_extent: float = 20.0  # larger clusters (buildings, walls) stay static
    seed: int = 0


def _rigid_fit_weighted(a: np.ndarray, b: np.ndarray,
                        w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares yaw (Kabsch in xy) plus 3-D translation mapping each of P point sets
    ``a`` (P, M, 3) onto its target ``b`` (P, M, 3), over the rows of weight 1 in ``w``
    (P, M): (P, 3, 3) rotations, (P, 3) translations."""
    count = w.sum(1)[:, None]
    ca = (w[:, None, :] @ a)[:, 0] / count
    cb = (w[:, None, :] @ b)[:, 0] / count
    weighted, db = _centred_xy(a, b, ca, cb, w)
    h = weighted.transpose(0, 2, 1) @ db
    yaw = np.arctan2(h[:, 0, 1] - h[:, 1, 0], h[:, 0, 0] + h[:, 1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((len(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot, cb - (rot @ ca[:, :, None])[:, :, 0]


@njit(cache=True, nogil=True)
def _centred_xy(a, b, ca, cb, w):  # pragma: no cover
    """(``(a[..., :2] - ca[:, None, :2]) * w[..., None]``, ``b[..., :2] - cb[:, None, :2]``)
    as numpy computes them (the same roundings, in the same layout) in one pass: the
    elementwise steps of :func:`_rigid_fit_weighted`, whose inner axis of 2 makes numpy's
    loops slow."""
    p, m = w.shape
    weighted = np.empty((p, m, 2))
    db = np.empty((p, m, 2))
    for i in range(p):
        for j in range(m):
            for k in range(2):
                weighted[i, j, k] = (a[i, j, k] - ca[i, k]) * w[i, j]
                db[i, j, k] = b[i, j, k] - cb[i, k]
    return weighted, db


@njit(cache=True, nogil=True)
def _shifted_rows(rotated, trans, live):  # pragma: no cover
    """``(rotated + trans[:, None])[live]`` (``rotated`` (R, M, 3), ``live`` (R, M)) as
    numpy computes it, in one pass without the (R, M, 3) sum."""
    out = np.empty((live.sum(), 3))
    q = 0
    for i in range(live.shape[0]):
        for j in range(live.shape[1]):
            if live[i, j]:
                for k in range(3):
                    out[q, k] = rotated[i, j, k] + trans[i, k]
                q += 1
    return out


@njit(cache=True, nogil=True)
def _matches(live, dist, near, at_idx, floor):  # pragma: no cover
    """Per row of the ICP: its matches (``near`` where ``dist`` is finite, over the
    ``live`` entries in order; -1 elsewhere), how many, and whether they repeat
    ``at_idx`` (asked only at the ``floor`` radius; False otherwise)."""
    rows, m = live.shape
    j = np.full((rows, m), -1)
    count = np.zeros(rows, np.int64)
    fixed = np.zeros(rows, np.bool_)
    q = 0
    for i in range(rows):
        same = floor
        for c in range(m):
            if live[i, c]:
                if np.isfinite(dist[q]):
                    j[i, c] = near[q]
                    count[i] += 1
                q += 1
            same = same and j[i, c] == at_idx[i, c]
        fixed[i] = same
    return j, count, fixed


def unexplained(points2: np.ndarray, ego: np.ndarray, columns1: Columns,
                radius: float) -> np.ndarray:
    """Mask of ``points2`` (pc2's frame) that no ego-moved pc1 point explains (none closer
    than ``radius``: *fresh* points, where moving things arrived), found as those points
    moved back onto pc1, distances being the same, and asked of ``columns1`` (pc1's
    :class:`Columns`: whether a point is near, not which). The fresh test of ``icp`` and
    of the FlowNet3D refinement."""
    back = _transform(points2, np.linalg.inv(ego))
    return ~columns1.any_within(back, radius)


def near_cells(points: np.ndarray, query: np.ndarray, reach: float) -> np.ndarray:
    """Mask of the ``points`` (xy: their first two columns) in or next to a ``reach``-sized
    grid cell holding a ``query`` point: every point within ``reach`` (per axis) of a
    query point, and some up to twice that."""
    if len(query) == 0:
        return np.zeros(len(points), bool)
    cells = np.floor(query[:, :2] / reach).astype(np.int64)
    lo, hi = column_bounds(cells)
    lo = lo - 1
    span = hi - lo + 2
    held = np.zeros(span, bool)
    held[cells[:, 0] - lo[0], cells[:, 1] - lo[1]] = True
    grown = held.copy()  # the 3 x 3 neighbourhood of every held cell
    grown[1:] |= held[:-1]
    grown[:-1] |= held[1:]
    row = grown.copy()
    grown[:, 1:] |= row[:, :-1]
    grown[:, :-1] |= row[:, 1:]
    return _in_cells(points, grown, int(lo[0]), int(lo[1]), float(reach))


@njit(cache=True, nogil=True)
def _in_cells(points, grown, lo0, lo1, reach):  # pragma: no cover
    """Mask of the ``points`` whose ``reach`` cell (``floor(xy / reach)``, as numpy
    computes it), less ``(lo0, lo1)``, is set in ``grown``; in one pass, without the
    per-axis temporaries."""
    mask = np.zeros(len(points), np.bool_)
    for i in range(len(points)):
        kx = int(np.floor(points[i, 0] / reach)) - lo0
        ky = int(np.floor(points[i, 1] / reach)) - lo1
        if 0 <= kx < grown.shape[0] and 0 <= ky < grown.shape[1]:
            mask[i] = grown[kx, ky]
    return mask


def voxel_labels(points: np.ndarray, voxel: float,
                 rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(index of one representative point per occupied voxel, voxel id of every point)
    of ``points`` (of ``points[rows]``, read in place, when given; the indices are then
    into ``rows``).

    The voxels are numbered in the order of their (x, y, z) cells and each is represented
    by its first point: ``np.unique`` of the cells' flat keys with ``return_index`` and
    ``return_inverse``, by a stable radix sort of the keys (numba) rather than a
    comparison sort (the same permutation: a stable sort's is unique)."""
    points = np.ascontiguousarray(points, np.float64)
    rows = np.arange(len(points)) if rows is None else np.asarray(rows, np.int64)
    if len(rows) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    flat, voxels = _voxel_keys(points, rows, float(voxel))
    return _unique_first(flat, int(voxels - 1).bit_length())


@njit(cache=True, nogil=True)
def _voxel_keys(points, rows, voxel):  # pragma: no cover
    """(one int64 per point ``points[rows[i]]``'s voxel, ordered as the cells (x, y, z):
    ``floor(p / voxel)`` less the lowest cell, flattened over the cells' span; the span's
    size)."""
    n = len(rows)
    keys = np.empty((n, 3), np.int64)
    lo = np.full(3, np.iinfo(np.int64).max)
    hi = np.full(3, np.iinfo(np.int64).min)
    for i in range(n):
        for a in range(3):
            k = int(np.floor(points[rows[i], a] / voxel))
            keys[i, a] = k
            lo[a] = min(lo[a], k)
            hi[a] = max(hi[a], k)
    span = hi - lo + 1
    flat = np.empty(n, np.int64)
    for i in range(n):
        flat[i] = ((keys[i, 0] - lo[0]) * span[1] + keys[i, 1] - lo[1]) * span[2] \
            + keys[i, 2] - lo[2]
    return flat, span[0] * span[1] * span[2]


@njit(cache=True, nogil=True)
def _radix_order(keys, bits):  # pragma: no cover
    """``np.argsort(keys, kind="stable")`` of keys in ``[0, 2**bits)``: a
    least-significant-digit radix sort, 11 bits a pass, each pass a stable counting sort
    (a stable sort's permutation is unique)."""
    n = len(keys)
    perm = np.arange(n)
    spare = np.empty(n, np.int64)
    for shift in range(0, max(bits, 1), 11):
        count = np.zeros(2049, np.int64)
        for i in range(n):
            count[((keys[perm[i]] >> shift) & 2047) + 1] += 1
        for d in range(2048):
            count[d + 1] += count[d]
        for i in range(n):
            d = (keys[perm[i]] >> shift) & 2047
            spare[count[d]] = perm[i]
            count[d] += 1
        perm, spare = spare, perm
    return perm


@njit(cache=True, nogil=True)
def _unique_first(flat, bits):  # pragma: no cover
    """``np.unique(flat, return_index=True, return_inverse=True)[1:]`` of keys in
    ``[0, 2**bits)``: :func:`_radix_order`, then one walk over the sorted keys."""
    n = len(flat)
    perm = _radix_order(flat, bits)
    first = np.empty(n, np.int64)
    inverse = np.empty(n, np.int64)
    voxels = -1
    for i in range(n):
        if i == 0 or flat[perm[i]] != flat[perm[i - 1]]:
            voxels += 1
            first[voxels] = perm[i]
        inverse[perm[i]] = voxels
    return first[:voxels + 1].copy(), inverse


def usable_clusters(warped: np.ndarray, objects: np.ndarray, settings: IcpSettings,
                    rows: np.ndarray | None = None) -> tuple[list[np.ndarray], int]:
    """(member rows of each usable cluster, clusters found) of the points ``objects``
    (ascending rows) of ``warped`` (ego-moved pc1): DBSCAN (:func:`dbscan_labels`) on one
    point per ``cluster_voxel`` voxel (:func:`voxel_labels`), the labels spread back to
    every point. Usable: at least 3 points and an xy extent within
    ``max_cluster_extent`` (larger ones are walls and rails), and with ``rows``, holding
    a queried row. With ``rows`` only the points in or next to a ``max_cluster_extent``
    grid cell holding a queried row are clustered (:func:`near_cells`): a cluster of at
    most that extent holding one lies within that of it, so its membership is the whole
    cloud's. Each cluster's members ascend, the clusters by label (lowest first point
    first); fewer than ``cluster_min_points`` points give none.

    The clustering of both ``icp`` (:meth:`IcpFlowEstimator._align_clusters`) and the
    FlowNet3D refinement (:class:`flowmot.flow.refine.RigidRefiner`)."""
    s = settings
    if rows is not None:
        objects = objects[near_cells(warped, warped[rows], s.max_cluster_extent)[objects]]
    if len(objects) < s.cluster_min_points:
        return [], 0
    reps, vox_of = voxel_labels(warped, s.cluster_voxel, objects)
    labels = dbscan_labels(warped[objects[reps]], s.cluster_eps,
                           s.cluster_min_points)[vox_of]
    found = int(labels.max() + 1)
    if found == 0:
        return [], 0
    # the points by cluster (noise first), each cluster's in their order; then per
    # cluster, in one pass over them: its xy extent, whether it holds a query
    order = _radix_order(labels + 1, found.bit_length())
    bounds = np.searchsorted(labels[order], np.arange(found + 1))
    grouped = objects[order[bounds[0]:]]
    heads, ends = bounds[:-1] - bounds[0], bounds[1:] - bounds[0]
    usable = (_xy_extents(warped, grouped, heads, ends) <= s.max_cluster_extent) \
        & (ends - heads >= 3)
    if rows is not None:
        queried = np.zeros(len(warped), bool)
        queried[rows] = True
        usable &= np.logical_or.reduceat(queried[grouped], heads)
    return [grouped[heads[c]:ends[c]] for c in np.flatnonzero(usable).tolist()], found


@njit(cache=True, nogil=True)
def _xy_extents(points, rows, heads, ends):  # pragma: no cover
    """Per group ``rows[heads[g]:ends[g]]`` of ``points``, the larger of its x and y
    ranges (:func:`extent` of its xy), in one pass without gathering the rows."""
    out = np.empty(len(heads))
    for g in range(len(heads)):
        r = rows[heads[g]]
        x0 = x1 = points[r, 0]
        y0 = y1 = points[r, 1]
        for i in range(heads[g] + 1, ends[g]):
            r = rows[i]
            x0, x1 = min(x0, points[r, 0]), max(x1, points[r, 0])
            y0, y1 = min(y0, points[r, 1]), max(y1, points[r, 1])
        out[g] = max(x1 - x0, y1 - y0)
    return out


def dbscan_labels(points: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN cluster labels (-1: noise), equal to scikit-learn's ``DBSCAN(eps,
    min_samples).fit_predict`` (Ester et al., KDD 1996) at a fraction of its overhead.

    Core points have at least ``min_samples`` points (themselves included) within ``eps``
    (distance at most ``eps``, as ``cKDTree.query_pairs``); clusters are the connected
    components of core points within ``eps`` of each other, numbered by their lowest point
    index (scikit-learn's visiting order); a non-core point within ``eps`` of core points
    joins the lowest-numbered of their clusters (the first that reaches it in that order).
    Neighbours come from xy columns ``eps`` wide (:class:`Columns`), each scanned over the
    heights within ``eps`` of the point's, components from a union-find, all in one numba
    pass per stage.
    """
    points = np.asarray(points, np.float64)
    n = len(points)
    if n == 0:
        return np.full(0, -1, np.int64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"dbscan_labels: points of shape {points.shape}; (N, 3) expected")
    cols = Columns(points, eps)
    return _dbscan(cols.points, cols.order, cols.starts, cols.low, cols.size,
                   int(cols.shape[0]), int(cols.shape[1]), float(eps) * float(eps),
                   int(min_samples))


@njit(cache=True, nogil=True)
def _root(parent, i):  # pragma: no cover
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True, nogil=True)
def _dbscan(cloud, order, starts, low, size, nx, ny, eps2, min_samples):  # pragma: no cover
    """:func:`dbscan_labels` on points sorted into columns at least ``sqrt(eps2)`` wide.

    One pass finds every pair of points within eps once (a point's own column above it,
    and the four columns after its own: the other four see it), counting both; the
    cores' components and the border points' clusters then come from those pairs."""
    n = len(cloud)
    count = np.ones(n, np.int64)  # by original index: the point itself
    first = np.empty(max(16, 8 * n), np.int64)  # the pairs within eps (original indices)
    second = np.empty(len(first), np.int64)
    pairs = 0
    for k in range(n):
        x, y, z = cloud[k, 0], cloud[k, 1], cloud[k, 2]
        cx = int(np.floor((x - low[0]) / size))
        cy = int(np.floor((y - low[1]) / size))
        for dx, dy in ((0, 0), (0, 1), (1, -1), (1, 0), (1, 1)):
            ix, iy = cx + dx, cy + dy
            if ix >= nx or iy < 0 or iy >= ny:
                continue
            c = ix * ny + iy
            lo = k + 1 if dx == 0 and dy == 0 else starts[c]
            # the heights within eps only (a column is sorted by height)
            for m in range(_first_within_height(cloud, lo, starts[c + 1], z, eps2),
                           starts[c + 1]):
                ez = cloud[m, 2] - z
                if ez > 0.0 and ez * ez > eps2:
                    break  # and every point above: no nearer than eps
                ex, ey = cloud[m, 0] - x, cloud[m, 1] - y
                if ex * ex + ey * ey + ez * ez > eps2:
                    continue
                if pairs == len(first):
                    first = np.concatenate((first, np.empty(len(first), np.int64)))
                    second = np.concatenate((second, np.empty(len(second), np.int64)))
                first[pairs], second[pairs] = order[k], order[m]
                pairs += 1
                count[order[k]] += 1
                count[order[m]] += 1
    core = count >= min_samples
    parent = np.arange(n)
    for p in range(pairs):
        a, b = first[p], second[p]
        if core[a] and core[b]:
            ra, rb = _root(parent, a), _root(parent, b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    labels = np.full(n, -1, np.int64)
    rank = np.full(n, -1, np.int64)
    next_label = 0
    for i in range(n):  # clusters numbered by their lowest core point
        if core[i]:
            r = _root(parent, i)
            if rank[r] < 0:
                rank[r] = next_label
                next_label += 1
            labels[i] = rank[r]
    for p in range(pairs):  # a border point joins the lowest cluster of its cores
        a, b = first[p], second[p]
        if core[a] != core[b]:
            inner, outer = (a, b) if core[a] else (b, a)
            if labels[outer] < 0 or labels[inner] < labels[outer]:
                labels[outer] = labels[inner]
    return labels


class IcpFlowEstimator(Estimator):
    """Ego registration + DBSCAN clusters + per-cluster rigid ICP (see the module docstring).

    After each call, :attr:`last_status` is one of ``"ok"``, ``"identical"`` (zero flow),
    ``"too-few-points"`` (zero flow), ``"registration-failed"`` (no ego motion assumed;
    clusters still aligned), :attr:`last_ego` the 4x4 ego pose used and
    :attr:`last_ego_status` how it was found (:attr:`Odometry.last_status`: ``"odometry"``,
    ``"resumed"``, ``"per-pair"``, ``"reinitialised"``, ``"failed"``).
    """

    def __init__(self, settings: IcpSettings | None = None, remove_ground: bool = False,
                 odometry: OdometrySettings | None = None):
        self.settings = settings or IcpSettings()
        self.remove_ground = remove_ground
        self.odometry = Odometry(odometry, planar=not remove_ground)
        s, o = self.settings, self.odometry.settings
        self.cache_key = (f"icp-v3-vx{o.voxel:g}-e{s.cluster_eps:g}-r{s.search_radius:g}"
                          f"-g{int(remove_ground)}")
        self.last_ego_status = "none"
        self.last_status = "ok"
        self.last_ego = np.eye(4)
        self._last_columns: tuple[np.ndarray, Columns] | None = None  # (last pc2, its columns)
        self.last_clusters = 0
        self.last_moving_clusters = 0
        _load_kernels()

    def _flag(self, status: str, message: str) -> None:
        self.last_status = status
        warnings.warn(f"{self.cache_key}: {message}", RuntimeWarning, stacklevel=3)

    def _estimate(self, pc1, pc2):
        return self._flow(pc1, pc2, None)

    def _estimate_at(self, pc1, pc2, rows):
        return self._flow(pc1, pc2, rows)[rows]

    def _flow(self, pc1: np.ndarray, pc2: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """Flow of every pc1 point; with ``rows``, exact only there: the ego motion is
        registered on the whole clouds, but only clusters holding a queried point are
        aligned, and only the points near the query are clustered
        (:func:`usable_clusters`)."""
        s = self.settings
        self.last_status, self.last_ego = "ok", np.eye(4)
        self.last_clusters = self.last_moving_clusters = 0
        n1 = len(pc1)
        if same_cloud(pc1, pc2):
            self.last_status = "identical"
            return np.zeros((n1, 3), np.float32)
        p1, p2 = pc1.astype(np.float64), pc2.astype(np.float64)
        columns2 = cloud_columns(p2)
        # in a sequence pc1 holds the last pc2's points: its columns serve the fresh test
        last, self._last_columns = self._last_columns, (p2, columns2)
        columns1 = last[1] if last is not None and same_cloud(last[0], p1) else None
        # every query of pc2 is asked of its columns (a k-d tree's answers, without one)
        ego, ok = self.odometry.register(p1, p2, columns2=columns2)
        self.last_ego_status = self.odometry.last_status
        if not ok:
            self._flag("registration-failed", "ego registration did not converge; "
                       "assuming no ego motion")
        self.last_ego = ego
        warped = _transform(p1, ego)
        flow = warped - p1
        if self.remove_ground:
            from flowmot.preprocess import ground_mask
            objects = np.flatnonzero(~ground_mask(p1))
        else:
            objects = np.arange(n1)
        clusters, self.last_clusters = usable_clusters(warped, objects, s, rows)
        if clusters:
            self._align_clusters(warped, clusters, p2, flow,
                                 functools.partial(self._fresh, p1, p2, ego, columns1),
                                 columns2)
        return flow.astype(np.float32)

    def _radii(self) -> list[float]:
        """The match radius of each ICP iteration (:meth:`_icp_from`): from twice the
        histogram bin (a start is that close to the mode) down to ``inlier_distance``."""
        s = self.settings
        return [max(s.inlier_distance, s.hist_bin * 2 * (1 - k / s.icp_iterations))
                for k in range(s.icp_iterations)]

    def _fresh(self, p1: np.ndarray, p2: np.ndarray, ego: np.ndarray,
               columns1: Columns | None = None) -> np.ndarray:
        """:func:`unexplained` of every pc2 point (asked of ``columns1``, pc1's
        :func:`cloud_columns`, built here when not given)."""
        columns1 = cloud_columns(p1) if columns1 is None else columns1
        return unexplained(p2, ego, columns1, self.settings.inlier_distance)

    def _align_clusters(self, warped, clusters, p2, flow, fresh, columns2=None) -> None:
        """Overwrite ``flow`` of the ``clusters`` (:func:`usable_clusters`' member rows)
        that move rigidly relative to the static scene. Each cluster draws its random
        subsets from its own generator (seeded by its first point), so a cluster's flow
        does not depend on which other clusters were aligned before it. ``fresh``: gives
        :meth:`_fresh`'s mask of pc2 (asked once a cluster is not static);
        ``columns2``: pc2's :func:`cloud_columns`.

        The clusters are handled together, stage by stage (their static fits in one
        neighbour query, their starts' ICP in one query per iteration, their landings in
        one): the same arithmetic per cluster as one at a time, without a Python round
        per cluster and iteration (measured: most of the time of the env's ``icp`` step)."""
        s = self.settings
        columns2 = cloud_columns(p2) if columns2 is None else columns2
        subsets = []  # (members, points, matching subset, generator)
        for members in clusters:
            rng = np.random.default_rng([s.seed, int(members[0])])
            cpts = warped[members]
            sub = cpts if len(cpts) <= s.max_cluster_points else cpts[
                rng.choice(len(cpts), s.max_cluster_points, replace=False)]
            subsets.append((members, cpts, sub, rng))
        clusters = subsets
        if not clusters:
            return
        static = _clipped_distances([c[2] for c in clusters], columns2, s.truncate)
        clusters = [(*c, st) for c, st in zip(clusters, static, strict=True)
                    if st >= s.static_fit]
        if not clusters:
            return
        is_fresh = fresh()
        fresh_pts = p2[is_fresh]
        starts = self._starts([c[2] for c in clusters],
                              cKDTree(fresh_pts) if len(fresh_pts) >= 3 else None,
                              [c[3] for c in clusters])
        fitted = [(c, st) for c, st in zip(clusters, starts, strict=True) if st is not None]
        if not fitted:
            return
        fits = self._best_fits([c[2] for c, _ in fitted], [st for _, st in fitted], p2,
                               columns2)
        kept = []
        for (members, cpts, sub, _, static), (rot, trans, rigid) in zip(
                (c for c, _ in fitted), fits, strict=True):
            if rigid > static - s.min_gain or rigid > s.max_ratio * static:
                continue
            centre = sub.mean(0)
            if np.linalg.norm(rot @ centre + trans - centre) < s.min_motion:
                continue  # within sampling noise of static: keep the ego flow
            kept.append((members, cpts, sub @ rot.T + trans, rot, trans))
        if not kept:
            return
        # A moving cluster lands where pc2 has points no static pc1 point explains; a
        # static one matched to a look-alike (the next pole, a repeated facade) does not.
        _, j = columns2.knn(np.concatenate([k[2] for k in kept]), k=1)
        landed = np.split(is_fresh[j], np.cumsum([len(k[2]) for k in kept])[:-1])
        for (members, cpts, _, rot, trans), fresh_share in zip(kept, landed, strict=True):
            if fresh_share.mean() < s.min_fresh:
                continue
            flow[members] = (cpts @ rot.T + trans) - warped[members] + flow[members]
            self.last_moving_clusters += 1

    def _starts(self, subs: list[np.ndarray], fresh: cKDTree | None,
                rngs: list[np.random.Generator]) -> list[np.ndarray | None]:
        """Initial translations ``(P, 3)`` of each cluster subset (None: no start).

        They are the modes of the xy histogram of displacements from the subset to *fresh*
        pc2 points near it (those no ego-moved pc1 point explains: where moving things
        arrived; guard rails and walls drop out). That is the ICP-Flow idea: the true
        motion is the displacement most point pairs agree on; the ``peaks`` best modes are
        each refined by rigid ICP (:meth:`_best_fits`).
        """
        s = self.settings
        if fresh is None or not subs:
            return [None] * len(subs)
        centres = np.array([sub.mean(0) for sub in subs])
        ends = np.cumsum([len(sub) for sub in subs])
        reach = s.search_radius + _xy_extents(np.concatenate(subs), np.arange(ends[-1]),
                                              ends - [len(sub) for sub in subs], ends)
        # unsorted: each point's indices in the tree's order, as a one-point query gives them
        near = fresh.query_ball_point(centres, r=reach, return_sorted=False)
        r, nb = s.search_radius, int(np.ceil(2 * s.search_radius / s.hist_bin))
        mids = (np.linspace(-r, r, nb + 1)[:-1] + np.linspace(-r, r, nb + 1)[1:]) / 2
        out: list[np.ndarray | None] = []
        for sub, near_fresh, rng in zip(subs, near, rngs, strict=True):
            if len(near_fresh) < 3:
                out.append(None)
                continue
            near_fresh = np.asarray(near_fresh)
            if len(near_fresh) > s.max_candidates:  # the xy of the candidates drawn
                near_fresh = near_fresh[rng.choice(len(near_fresh), s.max_candidates,
                                                   replace=False)]
            hsub = sub if len(sub) <= 64 else sub[rng.choice(len(sub), 64, replace=False)]
            hist = _displacement_histogram(fresh.data[near_fresh, :2],
                                           np.ascontiguousarray(hsub[:, :2]), r, nb,
                                           nb / (2 * r))
            if not hist.any():
                out.append(None)
                continue
            unique, top = _top_bins(hist, s.peaks)
            if not unique:  # counts tie where they are ranked: argsort's order decides
                top = np.argsort(hist)[::-1][: s.peaks]
                top = top[hist[top] > 0]  # counts fall along the ranking: stop at a 0
            out.append(np.stack([mids[top // nb], mids[top % nb], np.zeros(len(top))], 1)
                       if len(top) else None)
        return out

    def _best_fits(self, subs: list[np.ndarray], starts: list[np.ndarray], p2: np.ndarray,
                   columns2: Columns | None = None
                   ) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """(rot, trans, mean clipped distance) of each subset's best start after rigid ICP
        (:meth:`_icp_from`): the first of equal scores, as the starts are ranked."""
        s = self.settings
        owner = np.repeat(np.arange(len(subs)), [len(st) for st in starts])
        sizes = np.array([len(sub) for sub in subs])
        padded = np.zeros((len(subs), sizes.max(), 3))
        valid = np.arange(sizes.max())[None] < sizes[:, None]
        padded[valid] = np.concatenate(subs)
        columns2 = cloud_columns(p2) if columns2 is None else columns2
        rot, trans, matched, known = self._icp_matches(padded[owner], valid[owner], p2,
                                                       np.concatenate(starts), columns2)
        live = valid[owner]
        # = tree2.query(moved[live], k=1, distance_upper_bound=s.truncate), but where a
        # start's last match query was at its final pose and found a point (the nearest,
        # so within truncate too when no match radius exceeds it); hints: the points the
        # final poses were fitted to
        ask = live & ~(np.isfinite(known) & (max(self._radii()) <= s.truncate))
        d = np.where(live, known, np.inf)
        d[ask], _ = columns2.nearest(
            _shifted_rows(padded[owner] @ rot.transpose(0, 2, 1), trans, ask), s.truncate,
            matched[ask])
        scores = np.array([np.minimum(row[mine], s.truncate).mean()
                           for row, mine in zip(d, live, strict=True)])
        out = []
        first = 0
        for st in starts:  # each subset's rows are consecutive (owner ascends)
            best = first + int(np.argmin(scores[first:first + len(st)]))
            out.append((rot[best], trans[best], float(scores[best])))
            first += len(st)
        return out

    def _icp_from(self, subs: np.ndarray, valid: np.ndarray, p2: np.ndarray,
                  starts: np.ndarray, columns2: Columns | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Rigid point-to-point ICP (yaw + translation) of ``subs`` (R, M, 3; the rows of
        ``valid`` (R, M) are the points, the rest padding) onto pc2 from each translation
        in ``starts`` (R, 3), all R at once (one neighbour query per iteration); a start
        that keeps fewer than 3 matches stops there. Returns (R, 3, 3) rotations and (R, 3)
        translations. The matches are asked of ``columns2`` (pc2's :func:`cloud_columns`;
        built here when not given): the nearest pc2 point within the radius, as a k-d
        tree's bounded query gives it (:class:`Columns`), in about half its time.

        A start whose matches repeat those its pose was fitted to, once the match radius
        has shrunk to its floor, is at a fixed point (every later iteration would refit
        the same pairs): it stops there with the pose the remaining iterations would give.
        """
        rot, trans, _, _ = self._icp_matches(subs, valid, p2, starts, columns2)
        return rot, trans

    def _icp_matches(self, subs: np.ndarray, valid: np.ndarray, p2: np.ndarray,
                     starts: np.ndarray, columns2: Columns | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_icp_from`, the pc2 point (R, M) each row's final pose was fitted to
        (-1: none), and, for the starts that stopped before the last iteration (at a fixed
        point, or with too few matches), the distance of each of their points at the final
        pose to the match found there (inf: none within that iteration's radius; NaN for
        the starts fitted in the last iteration)."""
        n_starts, m = valid.shape
        rot = np.repeat(np.eye(3)[None], n_starts, 0)
        trans = starts.astype(np.float64).copy()
        radii = self._radii()
        columns2 = cloud_columns(p2) if columns2 is None else columns2
        running = np.ones(n_starts, bool)
        matched = np.full((n_starts, m), -1)  # the pc2 point each was fitted to (-1: none)
        known = np.full((n_starts, m), np.nan)
        for k, radius in enumerate(radii):
            idx = np.flatnonzero(running)
            every = len(idx) == n_starts  # then the running rows are the arrays themselves
            live, at_idx = (valid, matched) if every else (valid[idx], matched[idx])
            moved = _shifted_rows((subs if every else subs[idx]) @ rot[idx].transpose(0, 2, 1),
                                  trans[idx], live)  # the live rows, moved
            # the previous iteration's matches as hints: the same answers, found sooner
            dist, near = columns2.nearest(moved, radius, at_idx[live] if k else None)
            j, count, fixed = _matches(live, dist, near, at_idx,
                                       all(r == radius for r in radii[k:]))
            good = j >= 0
            fit = (count >= 3) & ~fixed
            if not fit.all():  # these stop at the pose just asked
                at_pose = np.full(live.shape, np.inf)
                at_pose[live] = dist
                known[idx[~fit]] = at_pose[~fit]
            running[idx[~fit]] = False
            if not fit.any():
                break
            sel = idx[fit]
            matched[sel] = j[fit]
            rot[sel], trans[sel] = _rigid_fit_weighted(subs[sel], p2[np.maximum(j[fit], 0)],
                                                       good[fit].astype(np.float64))
        return rot, trans, matched, known


@njit(cache=True, nogil=True)
def _displacement_histogram(pick, hsub, r, nb, scale):  # pragma: no cover
    """Counts (nb * nb,) of the xy displacements from each ``hsub`` point to each ``pick``
    point within ``r`` per axis, in ``nb`` bins a side over [-r, r] (np.histogram2d's
    bins: the last closed; ``scale = nb / (2 r)``), without the (H, K) arrays."""
    hist = np.zeros(nb * nb, np.int64)
    for a in range(len(hsub)):
        for b in range(len(pick)):
            dx = pick[b, 0] - hsub[a, 0]
            dy = pick[b, 1] - hsub[a, 1]
            if abs(dx) <= r and abs(dy) <= r:
                cx = min(int((dx + r) * scale), nb - 1)
                cy = min(int((dy + r) * scale), nb - 1)
                hist[cx * nb + cy] += 1
    return hist


@njit(cache=True, nogil=True)
def _top_bins(hist, peaks):  # pragma: no cover
    """(whether it is unique, the bins of the ``peaks`` highest nonzero counts, highest
    first): ``np.argsort(hist)[::-1][:peaks]`` less its zero counts, where no two of
    those counts are equal and, if ``peaks`` are nonzero, the lowest of them beats the
    next count; there any sort ranks them so. Elsewhere (not unique) the order of equal
    counts is the sort's own."""
    value = np.full(peaks + 1, -1, np.int64)
    index = np.full(peaks + 1, -1, np.int64)
    for b in range(len(hist)):
        v = hist[b]
        if v <= value[peaks]:
            continue
        k = peaks  # insertion after the equal counts already held
        while k > 0 and value[k - 1] < v:
            value[k], index[k] = value[k - 1], index[k - 1]
            k -= 1
        value[k], index[k] = v, b
    m = 0
    while m < peaks and value[m] > 0:
        m += 1
    for k in range(1, m):
        if value[k] == value[k - 1]:
            return False, index[:0]
    if m == peaks and value[peaks - 1] == value[peaks]:
        return False, index[:0]
    return True, index[:m].copy()


def _clipped_distances(subsets: list[np.ndarray], columns: Columns,
                       clip: float) -> list[float]:
    """Mean distance from the points of each subset to their nearest point of the cloud of
    ``columns`` (its :class:`Columns`: a k-d tree's distances), each clipped at ``clip``
    (so a few unmatched points cannot dominate), in one neighbour query."""
    queries = np.concatenate(subsets)
    d, _ = columns.nearest(queries, clip)
    parts = np.split(np.minimum(d, clip), np.cumsum([len(a) for a in subsets])[:-1])
    return [float(part.mean()) for part in parts]


def _load_kernels() -> None:
    """Run this module's numba kernels once on a few points, so that loading them from
    numba's cache (a fraction of a second) happens when the estimator is built, not inside
    the first pair it is timed on (the odometry loads :class:`Columns`' when built)."""
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0), [0.0]), -1).reshape(-1, 3)
    dbscan_labels(grid, 1.0, 2)
    voxel_labels(grid, 1.0)
    near_cells(grid, grid[:2], 1.0)
    usable_clusters(grid, np.arange(len(grid)), IcpSettings(cluster_min_points=2))
    _rigid_fit_weighted(grid[None], grid[None], np.ones((1, len(grid))))
    _shifted_rows(grid[None], np.zeros((1, 3)), np.ones((1, len(grid)), bool))
    _matches(np.ones((1, 2), bool), np.zeros(2), np.zeros(2, np.int64),
             np.zeros((1, 2), np.int64), True)
    _displacement_histogram(grid[:, :2], grid[:, :2], 1.0, 4, 2.0)
    _top_bins(np.arange(4), 3)


def make_icp(**_: object) -> IcpFlowEstimator:
    """The ``icp`` estimator with default settings."""
    return IcpFlowEstimator()
