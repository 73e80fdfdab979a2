"""A training-free scene-flow estimator in the spirit of ICP-Flow (Lin & Caesar, CVPR 2024).

1. **Ego motion** by registering pc1 onto pc2 with KISS-ICP's point-to-point ICP (robust
   Geman-McClure kernel, voxel hash map of pc2, coarse then fine pass): the rigid
   ``T_ego`` with ``T_ego p1 ~ p2`` for static points. :func:`register_pair` is reused by
   the label-free real-data checks (``flowmot.flow.realcheck``).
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

Bad input never raises: fewer than ``MIN_POINTS`` finite points, identical clouds, or a
registration that does not converge (absurd pose, or worse than no motion) give zero or
ego flow, and :attr:`IcpFlowEstimator.last_status` says which (the base class already
drops NaN/inf rows with a warning).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowmot.flow.base import MIN_POINTS, Estimator, same_cloud


@dataclass(frozen=True)
class IcpSettings:
    """Tuning of :class:`IcpFlowEstimator` (metres unless stated)."""

    voxel: float = 1.0            # KISS-ICP map voxel (source points at 1.5x)
    coarse_distance: float = 4.0  # max correspondence distance, coarse pass (highway ego)
    fine_distance: float = 0.6    # fine pass
    max_translation: float = 6.0  # ego step beyond this: registration failed
    max_yaw_deg: float = 35.0     # ego turn beyond this: registration failed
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


def _transform(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]


def register_pair(pc1: np.ndarray, pc2: np.ndarray, voxel: float = 1.0,
                  coarse_distance: float = 4.0, fine_distance: float = 0.6,
                  initial: np.ndarray | None = None, refine_iterations: int = 10,
                  x_starts: tuple[float, ...] = (0.0, -1.0, -2.0, -3.0),
                  planar: bool = False) -> np.ndarray:
    """4x4 rigid pose ``T`` with ``T @ p1 ~ p2`` for the static scene.

    Coarse: KISS-ICP. Its odometry pipeline (``KissICP.register_frame``) keeps a local map
    and a constant-velocity prior across a sequence; two scans have no such prior, so we
    use its building blocks directly: a ``VoxelHashMap`` holding pc2 and its robust
    point-to-point ``Registration.align_points_to_map`` of the voxel-downsampled pc1
    (wide, then narrower correspondences). It starts from each forward ego step in
    ``x_starts`` (static points move by ``-step`` along x) and keeps the pose under which
    most pc1 points land within 0.2 m of pc2: on a highway, traffic moving with the ego
    makes "no motion" a strong local optimum, and guard rails do not fix the step along
    the road (measured: from identity alone, 7 of 7 highway pairs failed).
    Fine: scan-to-scan, point-to-point is biased by the two scans' different sampling
    (on the KITTI sample its translation moved by up to 9 cm with the voxel size), so the
    pose is refined by a robust point-to-plane ICP (:func:`refine_point_to_plane`).

    ``planar=True`` solves only x, y and yaw (z, roll and pitch kept 0): for clouds
    without ground, where the height of the step is barely observable (measured: up to
    0.11 m of z error on simulated highway pairs, whose true step has none).
    """
    from kiss_icp.mapping import VoxelHashMap
    from kiss_icp.registration import Registration
    from kiss_icp.voxelization import voxel_down_sample

    pc1, pc2 = np.asarray(pc1, np.float64)[:, :3], np.asarray(pc2, np.float64)[:, :3]
    src = voxel_down_sample(pc1, voxel * 1.5)
    dst = voxel_down_sample(pc2, voxel * 0.5)
    vmap = VoxelHashMap(voxel_size=voxel, max_distance=1e4, max_points_per_voxel=20)
    vmap.add_points(dst)
    reg = Registration(max_num_iterations=100, convergence_criterion=1e-4, max_num_threads=1)
    base = np.eye(4) if initial is None else np.asarray(initial, np.float64)
    probe = voxel_down_sample(pc1, 1.0)
    tree = cKDTree(pc2)
    best, best_share = base, -1.0
    for x0 in x_starts if initial is None else (0.0,):
        pose = base.copy()
        pose[0, 3] += x0
        for dist in (coarse_distance, coarse_distance / 3.0):
            pose = reg.align_points_to_map(points=src, voxel_map=vmap, initial_guess=pose,
                                           max_correspondance_distance=dist, kernel=dist / 3.0)
        pose = np.asarray(pose, np.float64)
        share = inlier_share(_transform(probe, pose), tree, 0.3)
        if share > best_share + 1e-9:
            best, best_share = pose, share
        if best_share >= 0.9:
            break  # nearly every point explained: no other start can do much better
    best = np.asarray(reg.align_points_to_map(
        points=src, voxel_map=vmap, initial_guess=best,
        max_correspondance_distance=fine_distance, kernel=fine_distance / 3.0), np.float64)
    if planar:
        best = _planar(best)
    if refine_iterations > 0:
        best = refine_point_to_plane(voxel_down_sample(pc1, 0.6), pc2, best, tree=tree,
                                     iterations=refine_iterations, max_distance=fine_distance,
                                     planar=planar)
    return best


def _planar(pose: np.ndarray) -> np.ndarray:
    """The yaw and xy translation of ``pose`` (z, roll, pitch dropped)."""
    yaw = np.arctan2(pose[1, 0], pose[0, 0])
    out = np.eye(4)
    out[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    out[:2, 3] = pose[:2, 3]
    return out


def _normals_at(points: np.ndarray, cloud: np.ndarray, tree: cKDTree,
                k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (smallest-eigenvalue direction of the k-NN covariance in ``cloud``) and
    planarity ``(l2 - l1) / l3`` at ``points``."""
    _, idx = tree.query(points, k=min(k, len(cloud)))
    nb = cloud[idx] - cloud[idx].mean(1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    planarity = (w[:, 1] - w[:, 0]) / np.maximum(w[:, 2], 1e-12)
    return v[:, :, 0], planarity


def refine_point_to_plane(src: np.ndarray, dst: np.ndarray, pose: np.ndarray,
                          iterations: int = 15, max_distance: float = 0.6,
                          tree: cKDTree | None = None, planar: bool = False) -> np.ndarray:
    """Robust (Geman-McClure) point-to-plane ICP of ``src`` onto ``dst`` from ``pose``.

    Each step linearises the rotation, solves the 6x6 normal equations of
    ``n_q . (R p + t - q)`` over correspondences within ``max_distance`` (shrinking to a
    third of it), and composes the update. Returns ``pose`` unchanged when fewer than 12
    usable correspondences exist.
    """
    if len(src) < 12 or len(dst) < 12:
        return pose
    tree = cKDTree(dst) if tree is None else tree
    # Normals only where they are needed: at pc2 points near the initially moved source.
    _, near = tree.query(src @ pose[:3, :3].T + pose[:3, 3], k=1)
    need = np.unique(near)
    normals = np.zeros((len(dst), 3))
    planarity = np.zeros(len(dst))
    normals[need], planarity[need] = _normals_at(dst[need], dst, tree)
    pose = pose.copy()
    for it in range(iterations):
        dist = max_distance * (1.0 - (2.0 / 3.0) * it / max(1, iterations - 1))
        moved = src @ pose[:3, :3].T + pose[:3, 3]
        d, j = tree.query(moved, k=1, distance_upper_bound=dist)
        ok = np.isfinite(d)
        ok[ok] &= planarity[j[ok]] > 0.3
        if ok.sum() < 12:
            break
        p, n, q = moved[ok], normals[j[ok]], dst[j[ok]]
        r = ((p - q) * n).sum(1)
        kernel = dist / 3.0
        w = (kernel ** 2 / (kernel + r ** 2)) ** 2 / kernel ** 2
        jac = np.hstack([np.cross(p, n), n])
        if planar:  # unknowns: yaw, tx, ty
            jac = jac[:, [2, 3, 4]]
        x = np.linalg.solve((jac * w[:, None]).T @ jac + 1e-9 * np.eye(jac.shape[1]),
                            -(jac.T @ (w * r)))
        if planar:
            x = np.array([0.0, 0.0, x[0], x[1], x[2], 0.0])
        ax, ay, az = x[:3]
        rot = np.array([[1.0, -az, ay], [az, 1.0, -ax], [-ay, ax, 1.0]])
        u, _, vt = np.linalg.svd(rot)
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = u @ vt, x[3:]
        pose = step @ pose
        if np.linalg.norm(x) < 1e-6:
            break
    return pose


def inlier_share(a: np.ndarray, tree: cKDTree, distance: float) -> float:
    """Share of points of ``a`` within ``distance`` of the points in ``tree``."""
    if len(a) == 0:
        return 0.0
    d, _ = tree.query(a, k=1, distance_upper_bound=distance)
    return float(np.isfinite(d).mean())


def clipped_distance(a: np.ndarray, tree: cKDTree, clip: float) -> float:
    """Mean distance from the points of ``a`` to their nearest neighbour in ``tree``, each
    clipped at ``clip`` (so a few unmatched points cannot dominate)."""
    d, _ = tree.query(a, k=1, distance_upper_bound=clip)
    return float(np.minimum(d, clip).mean())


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


def ego_pose(pc1: np.ndarray, pc2: np.ndarray, settings: IcpSettings | None = None,
             planar: bool = True, tree2: cKDTree | None = None) -> tuple[np.ndarray, bool]:
    """(4x4 ego pose, converged) from :func:`register_pair`, checked for sanity.

    A step beyond ``max_translation`` / ``max_yaw_deg``, or a pose that leaves fewer than
    10 % of pc1 points within ``inlier_distance`` of pc2, counts as not converged and
    gives the identity (no ego motion assumed).
    """
    s = settings or IcpSettings()
    p1, p2 = np.asarray(pc1, np.float64)[:, :3], np.asarray(pc2, np.float64)[:, :3]
    if len(p1) < MIN_POINTS or len(p2) < MIN_POINTS:
        return np.eye(4), False
    tree2 = cKDTree(p2) if tree2 is None else tree2
    ego = register_pair(p1, p2, s.voxel, s.coarse_distance, s.fine_distance, planar=planar)
    turn = np.degrees(abs(np.arctan2(ego[1, 0], ego[0, 0])))
    ok = bool(np.isfinite(ego).all() and np.linalg.norm(ego[:3, 3]) <= s.max_translation
              and turn <= s.max_yaw_deg)
    if ok:
        probe = p1[np.random.default_rng(s.seed).choice(len(p1), min(len(p1), 2000),
                                                        replace=False)]
        ok = inlier_share(_transform(probe, ego), tree2, s.inlier_distance) >= 0.1
    return (ego, True) if ok else (np.eye(4), False)


class IcpFlowEstimator(Estimator):
    """Ego registration + DBSCAN clusters + per-cluster rigid ICP (see the module docstring).

    After each call, :attr:`last_status` is one of ``"ok"``, ``"identical"`` (zero flow),
    ``"too-few-points"`` (zero flow), ``"registration-failed"`` (no ego motion assumed;
    clusters still aligned) and :attr:`last_ego` the 4x4 ego pose used.
    """

    def __init__(self, settings: IcpSettings | None = None, remove_ground: bool = False):
        self.settings = settings or IcpSettings()
        self.remove_ground = remove_ground
        s = self.settings
        self.cache_key = (f"icp-v1-vx{s.voxel:g}-e{s.cluster_eps:g}-r{s.search_radius:g}"
                          f"-g{int(remove_ground)}")
        self.last_status = "ok"
        self.last_ego = np.eye(4)
        self.last_clusters = 0
        self.last_moving_clusters = 0

    def _flag(self, status: str, message: str) -> None:
        self.last_status = status
        warnings.warn(f"{self.cache_key}: {message}", RuntimeWarning, stacklevel=3)

    def _estimate(self, pc1, pc2):
        s = self.settings
        self.last_status, self.last_ego = "ok", np.eye(4)
        self.last_clusters = self.last_moving_clusters = 0
        n1 = len(pc1)
        if same_cloud(pc1, pc2):
            self.last_status = "identical"
            return np.zeros((n1, 3), np.float32)
        p1, p2 = pc1.astype(np.float64), pc2.astype(np.float64)
        tree2 = cKDTree(p2)
        ego, ok = ego_pose(p1, p2, s, planar=not self.remove_ground, tree2=tree2)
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
        if len(objects) >= s.cluster_min_points:
            self._align_clusters(warped, objects, p2, tree2, flow)
        return flow.astype(np.float32)

    def _align_clusters(self, warped, objects, p2, tree2, flow) -> None:
        """Overwrite ``flow`` of clusters that move rigidly relative to the static scene."""
        from sklearn.cluster import DBSCAN

        s = self.settings
        rng = np.random.default_rng(s.seed)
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
        hist, ex, ey = np.histogram2d(d[:, 0], d[:, 1], bins=nb,
                                      range=[[-s.search_radius, s.search_radius]] * 2)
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
