"""A training-free scene-flow estimator in the spirit of ICP-Flow (Lin & Caesar, CVPR 2024).

1. **Ego motion** from :class:`flowmot.flow.odometry.Odometry`: the rigid ``T_ego`` with
   ``T_ego p1 ~ p2`` for static points, as KISS-ICP odometry when the pair continues the
   previous call's (constant-velocity start, local voxel map, adaptive threshold; one
   registration), per pair otherwise (flagged in :attr:`IcpFlowEstimator.last_ego_status`).
   The same class serves the ego-compensated FlowNet3D and the label-free real-data
   checks (``flowmot.flow.realcheck``).
2. **Ground removal** (``remove_ground=True``, :func:`flowmot.preprocess.ground_mask`): ground
   points get the ego flow and are not clustered. Off in the registered ``icp``: FlowMOT's
   tracker and ``eval-flow`` already pass non-ground clouds (docs/architecture.md's seam),
   and a second segmentation of a ground-free cloud would label object bottoms as ground.
3. **Clustering** of the ego-compensated non-ground pc1 points (scikit-learn DBSCAN on a
   voxel-downsampled copy, labels spread back to every point).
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

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowmot.flow.base import Estimator, same_cloud
from flowmot.flow.odometry import (  # noqa: F401  (register_pair, ego_pose: public here too)
    Odometry,
    OdometrySettings,
    _transform,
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


def _rigid_fit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares yaw (Kabsch in xy) plus 3-D translation mapping ``a`` onto ``b``."""
    ca, cb = a.mean(0), b.mean(0)
    h = (a[:, :2] - ca[:2]).T @ (b[:, :2] - cb[:2])
    yaw = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot, cb - rot @ ca


def clipped_distance(a: np.ndarray, tree: cKDTree, clip: float) -> float:
    """Mean distance from the points of ``a`` to their nearest neighbour in ``tree``, each
    clipped at ``clip`` (so a few unmatched points cannot dominate)."""
    d, _ = tree.query(a, k=1, distance_upper_bound=clip)
    return float(np.minimum(d, clip).mean())


def near_cells(points: np.ndarray, query: np.ndarray, reach: float) -> np.ndarray:
    """Mask of the ``points`` (xy) in or next to a ``reach``-sized grid cell holding a
    ``query`` point: every point within ``reach`` (per axis) of a query point, and some
    up to twice that."""
    if len(query) == 0:
        return np.zeros(len(points), bool)
    cells = np.unique(np.floor(query / reach).astype(np.int64), axis=0)
    grown = np.unique((cells[:, None, :] + np.array(
        [[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)])[None]).reshape(-1, 2), axis=0)
    key = np.floor(points / reach).astype(np.int64)
    lo = grown.min(0)
    span = grown.max(0) - lo + 1
    inside = ((key >= lo) & (key < lo + span)).all(1)
    flat = (key[inside] - lo) @ np.array([span[1], 1])
    mask = np.zeros(len(points), bool)
    mask[np.flatnonzero(inside)[np.isin(flat, (grown - lo) @ np.array([span[1], 1]))]] = True
    return mask


def voxel_labels(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """(index of one representative point per occupied voxel, voxel id of every point)."""
    if len(points) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(0)
    span = keys.max(0) + 1
    # One int64 per voxel, ordered as the rows (x, y, z): 1-D unique is ~4x faster than
    # unique over rows and gives the same voxels in the same order.
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


class IcpFlowEstimator(Estimator):
    """Ego registration + DBSCAN clusters + per-cluster rigid ICP (see the module docstring).

    After each call, :attr:`last_status` is one of ``"ok"``, ``"identical"`` (zero flow),
    ``"too-few-points"`` (zero flow), ``"registration-failed"`` (no ego motion assumed;
    clusters still aligned), :attr:`last_ego` the 4x4 ego pose used and
    :attr:`last_ego_status` how it was found (:attr:`Odometry.last_status`: ``"odometry"``,
    ``"per-pair"``, ``"reinitialised"``, ``"failed"``).
    """

    def __init__(self, settings: IcpSettings | None = None, remove_ground: bool = False,
                 odometry: OdometrySettings | None = None):
        self.settings = settings or IcpSettings()
        self.remove_ground = remove_ground
        self.odometry = Odometry(odometry, planar=not remove_ground)
        s, o = self.settings, self.odometry.settings
        self.cache_key = (f"icp-v2-vx{o.voxel:g}-e{s.cluster_eps:g}-r{s.search_radius:g}"
                          f"-g{int(remove_ground)}")
        self.last_ego_status = "none"
        self.last_status = "ok"
        self.last_ego = np.eye(4)
        self.last_clusters = 0
        self.last_moving_clusters = 0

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
        aligned, and only the points near the query are clustered (those in or next to a
        ``max_cluster_extent`` grid cell holding a queried point: a cluster of at most that
        extent holding one lies within that of it, so its membership is the full path's)."""
        s = self.settings
        self.last_status, self.last_ego = "ok", np.eye(4)
        self.last_clusters = self.last_moving_clusters = 0
        n1 = len(pc1)
        if same_cloud(pc1, pc2):
            self.last_status = "identical"
            return np.zeros((n1, 3), np.float32)
        p1, p2 = pc1.astype(np.float64), pc2.astype(np.float64)
        tree2 = cKDTree(p2)
        ego, ok = self.odometry.register(p1, p2, tree2=tree2)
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
        queried = None
        if rows is not None:
            queried = np.zeros(n1, bool)
            queried[rows] = True
            objects = objects[near_cells(warped[objects, :2], warped[rows, :2],
                                         s.max_cluster_extent)]
        if len(objects) >= s.cluster_min_points:
            self._align_clusters(warped, objects, p2, tree2, flow, queried)
        return flow.astype(np.float32)

    def _align_clusters(self, warped, objects, p2, tree2, flow, queried=None) -> None:
        """Overwrite ``flow`` of clusters that move rigidly relative to the static scene
        (only of those holding a ``queried`` point, when given). Each cluster draws its
        random subsets from its own generator (seeded by its first point), so a cluster's
        flow does not depend on which other clusters were aligned before it."""
        from sklearn.cluster import DBSCAN

        s = self.settings
        pts = warped[objects]
        reps, vox_of = voxel_labels(pts, s.cluster_voxel)
        dbscan = DBSCAN(eps=s.cluster_eps, min_samples=s.cluster_min_points)
        labels_rep = dbscan.fit_predict(pts[reps])
        labels = labels_rep[vox_of]
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(labels.max() + 2))
        self.last_clusters = int(labels.max() + 1)
        d_fresh, _ = cKDTree(warped).query(p2, k=1, distance_upper_bound=s.inlier_distance)
        is_fresh = ~np.isfinite(d_fresh)
        fresh_pts = p2[is_fresh]
        fresh = cKDTree(fresh_pts) if len(fresh_pts) >= 3 else None
        for c in range(self.last_clusters):
            members = objects[order[bounds[c]:bounds[c + 1]]]
            if queried is not None and not queried[members].any():
                continue
            rng = np.random.default_rng([s.seed, int(members.min())])
            cpts = warped[members]
            extent = np.ptp(cpts[:, :2], axis=0).max()
            if extent > s.max_cluster_extent or len(cpts) < 3:
                continue
            sub = cpts if len(cpts) <= s.max_cluster_points else cpts[
                rng.choice(len(cpts), s.max_cluster_points, replace=False)]
            static = clipped_distance(sub, tree2, s.truncate)
            if static < s.static_fit:
                continue
            fit = self._fit_cluster(sub, p2, tree2, fresh, rng)
            if fit is None:
                continue
            rot, trans, rigid = fit
            if rigid > static - s.min_gain or rigid > s.max_ratio * static:
                continue
            centre = sub.mean(0)
            if np.linalg.norm(rot @ centre + trans - centre) < s.min_motion:
                continue  # within sampling noise of static: keep the ego flow
            # A moving cluster lands where pc2 has points no static pc1 point explains; a
            # static one matched to a look-alike (the next pole, a repeated facade) does not.
            _, j = tree2.query(sub @ rot.T + trans, k=1)
            if is_fresh[j].mean() < s.min_fresh:
                continue
            flow[members] = (cpts @ rot.T + trans) - warped[members] + flow[members]
            self.last_moving_clusters += 1

    def _fit_cluster(self, sub, p2, tree2, fresh, rng):
        """(rot, trans, mean clipped distance) of a cluster subset's rigid motion, or None.

        Initial translations are the modes of the xy histogram of displacements from the
        subset to *fresh* pc2 points near it (those no ego-moved pc1 point explains: where
        moving things arrived; guard rails and walls drop out). That is the ICP-Flow idea:
        the true motion is the displacement most point pairs agree on. The ``peaks`` best
        modes are each refined by rigid ICP (yaw + translation); the best fit is returned.
        """
        s = self.settings
        centre = sub.mean(0)
        reach = s.search_radius + np.ptp(sub[:, :2], 0).max()
        near_fresh = fresh.query_ball_point(centre, r=reach) if fresh is not None else []
        if len(near_fresh) < 3:
            return None
        fresh_pts = fresh.data[near_fresh]
        pick = fresh_pts if len(fresh_pts) <= s.max_candidates else fresh_pts[
            rng.choice(len(fresh_pts), s.max_candidates, replace=False)]
        hsub = sub if len(sub) <= 64 else sub[rng.choice(len(sub), 64, replace=False)]
        d = (pick[None, :, :2] - hsub[:, None, :2]).reshape(-1, 2)
        d = d[np.abs(d).max(1) <= s.search_radius]
        if len(d) == 0:
            return None
        nb = int(np.ceil(2 * s.search_radius / s.hist_bin))
        # np.histogram2d's bins, counted with one bincount (a tenth of its time)
        cell = np.minimum(((d + s.search_radius) * (nb / (2 * s.search_radius))).astype(np.int64),
                          nb - 1)
        hist = np.bincount(cell[:, 0] * nb + cell[:, 1], minlength=nb * nb).reshape(nb, nb)
        ex = ey = np.linspace(-s.search_radius, s.search_radius, nb + 1)
        best = None
        for flat in np.argsort(hist, axis=None)[::-1][: s.peaks]:
            ix, iy = np.unravel_index(int(flat), hist.shape)
            if hist[ix, iy] <= 0:
                break
            trans = np.array([(ex[ix] + ex[ix + 1]) / 2, (ey[iy] + ey[iy + 1]) / 2, 0.0])
            rot = np.eye(3)
            for k in range(s.icp_iterations):
                moved = sub @ rot.T + trans
                radius = max(s.inlier_distance, s.hist_bin * 2 * (1 - k / s.icp_iterations))
                dist, j = tree2.query(moved, k=1, distance_upper_bound=radius)
                good = np.isfinite(dist)
                if good.sum() < 3:
                    break
                rot, trans = _rigid_fit(sub[good], p2[j[good]])
            score = clipped_distance(sub @ rot.T + trans, tree2, s.truncate)
            if best is None or score < best[2]:
                best = (rot, trans, score)
        return best


def make_icp(**_: object) -> IcpFlowEstimator:
    """The ``icp`` estimator with default settings."""
    return IcpFlowEstimator()
