"""Ego motion: the rigid pose between two LiDAR scans, per pair or as odometry over a sequence.

Two paths, one class (:class:`Odometry`), used by every estimator that needs the ego
motion (``icp``, the ego-compensated FlowNet3D) and by the label-free real-data checks:

* **Odometry** (a sequence: this call's first cloud is the previous call's second). As
  KISS-ICP's pipeline (Vizzo et al., RA-L 2023) does: the scan is registered with its
  robust point-to-point ICP onto a voxel map (``VoxelHashMap``), starting from the
  previous pair's motion (constant velocity), with its adaptive correspondence threshold;
  then refined point-to-plane against the scan before. One registration per pair. Unlike
  KISS-ICP, the map holds the previous scan alone (see :meth:`Odometry._track`). A pair
  after a gap (its first cloud is not the last call's second: pairs served from a flow
  cache never reach the estimator) whose first cloud is where the last motion takes the
  last second cloud resumes the chain (``"resumed"``) the same way.
* **Per pair** (the first pair of a sequence, a lone pair, or a pair whose odometry
  residual says the ego jumped: :func:`register_pair`): no prior, so several forward-step
  starts, kept by inlier share, then a point-to-plane refinement. Flagged in
  :attr:`Odometry.last_status` (``"per-pair"``, ``"reinitialised"``).

A jump (a dropped frame, a teleport) shows as a residual: the share of the first cloud's
points that the registered pose puts within ``inlier_distance`` of the second falls below
``jump_ratio`` of the mean share of the chain's last ``jump_window`` pairs. The pair is
then also registered per pair; when that explains more points, it is taken
(``"reinitialised"``: a new chain, whose prior stays the motion before the jump) and the
sequence goes on; otherwise the scene itself changed and the odometry pose stays. A pair
that neither path registers gives the identity (``"failed"``) and the next pair starts
afresh.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit

from flowmot.flow.base import MIN_POINTS
from flowmot.flow.neighbours import Columns, load_kernels


@dataclass(frozen=True)
class OdometrySettings:
    """Tuning of :class:`Odometry` and :func:`ego_pose` (metres unless stated)."""

    voxel: float = 1.0            # KISS-ICP map voxel (map points at 0.5x, source at 1.5x)
    coarse_distance: float = 4.0  # per pair: max correspondence distance, coarse pass
    fine_distance: float = 0.6    # per pair: fine pass
    max_range: float = 100.0      # map points farther than this from the sensor are dropped
    max_points_per_voxel: int = 20
    initial_threshold: float = 2.0  # KISS-ICP's adaptive threshold: first sigma ...
    min_motion: float = 0.1       # ... and the smallest deviation it learns from
    max_translation: float = 6.0  # ego step beyond this: registration failed
    max_yaw_deg: float = 35.0     # ego turn beyond this: registration failed
    inlier_distance: float = 0.25  # residual: points within this of the other cloud
    min_inlier_share: float = 0.1  # fewer: registration failed
    jump_ratio: float = 0.7       # odometry share below this x the recent mean: a jump?
    jump_window: int = 5          # pairs in that mean
    probe_points: int = 2000      # points of the first cloud the residual is measured on
    refine_iterations: int = 10  # point-to-plane refinement, per pair ...
    odometry_refine_iterations: int = 5  # ... and from the odometry pose (a closer start)
    refine_voxel: float = 0.8     # odometry refinement: one source point per voxel of this
    seed: int = 0


#: width [m] of :func:`cloud_columns`: measured fastest for the ICP loops' queries, which
#: pass their last matches as hints (0.25-1.2 m on a highway env's pairs: 0.25 m 1.6x the
#: time of 0.8 m, wider no faster)
COLUMN_WIDTH = 0.8


def cloud_columns(points: np.ndarray, width: float = COLUMN_WIDTH) -> Columns:
    """The xy columns of a scan that the fixed-radius queries of the registration (the
    refinement's correspondences, the residual) and of ``icp``'s cluster ICP ask."""
    return Columns(points, width)


def _transform(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]


def register_pair(pc1: np.ndarray, pc2: np.ndarray, voxel: float = 1.0,
                  coarse_distance: float = 4.0, fine_distance: float = 0.6,
                  initial: np.ndarray | None = None, refine_iterations: int = 10,
                  x_starts: tuple[float, ...] = (0.0, -1.0, -2.0, -3.0),
                  planar: bool = False, columns: Columns | None = None) -> np.ndarray:
    """4x4 rigid pose ``T`` with ``T @ p1 ~ p2`` for the static scene (``columns``: pc2's
    :func:`cloud_columns`, when the caller has them; every neighbour query of pc2 is asked
    of them).

    The per-pair path of :class:`Odometry` (a sequence has the previous pair's motion as
    its prior; a lone pair has none). Coarse: KISS-ICP's building blocks: a
    ``VoxelHashMap`` holding pc2 and its robust
    point-to-point ``Registration.align_points_to_map`` of the voxel-downsampled pc1
    (wide, then narrower correspondences). It starts from each forward ego step in
    ``x_starts`` (static points move by ``-step`` along x) and keeps the pose under which
    most pc1 points land within 0.2 m of pc2: on a highway, traffic moving with the ego
    makes "no motion" a strong local optimum, and guard rails do not fix the step along
    the road (measured: from identity alone, 7 of 7 highway pairs failed).
    Fine: scan-to-scan, point-to-point is biased by the two scans' different sampling
    (on the KITTI sample its translation moved by up to 9 cm with the voxel size), so the
    pose is refined by a robust point-to-plane ICP (:func:`refine_point_to_plane`).

    ``planar=True`` solves x, y and yaw in the coarse passes and adds the height of the step
    in the refinement (roll and pitch kept 0): for clouds without ground, where roll and
    pitch couple with the height. Measured on a simulated highway root with terrain
    (58 pairs, true steps of up to 0.12 m in z): 6 degrees of freedom miss the step by up
    to 0.75 m in z, x-y-yaw alone by up to 0.12 m, x-y-z-yaw by <= 0.07 m on 57 pairs.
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
    columns = cloud_columns(pc2) if columns is None else columns
    best, best_share = base, -1.0
    for x0 in x_starts if initial is None else (0.0,):
        pose = base.copy()
        pose[0, 3] += x0
        for dist in (coarse_distance, coarse_distance / 3.0):
            pose = reg.align_points_to_map(points=src, voxel_map=vmap, initial_guess=pose,
                                           max_correspondance_distance=dist, kernel=dist / 3.0)
        pose = np.asarray(pose, np.float64)
        share = inlier_share(_transform(probe, pose), columns, 0.3)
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
        best = refine_point_to_plane(voxel_down_sample(pc1, 0.6), pc2, best,
                                     iterations=refine_iterations, max_distance=fine_distance,
                                     planar=planar, columns=columns)
    return best


def _planar(pose: np.ndarray) -> np.ndarray:
    """The yaw and xy translation of ``pose`` (z, roll, pitch dropped)."""
    yaw = np.arctan2(pose[1, 0], pose[0, 0])
    out = np.eye(4)
    out[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    out[:2, 3] = pose[:2, 3]
    return out


def _normals_at(points: np.ndarray, cloud: np.ndarray, columns: Columns,
                k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (smallest-eigenvalue direction of the k-NN covariance in ``cloud``) and
    planarity ``(l2 - l1) / l3`` at ``points`` (the neighbours asked of ``columns``,
    ``cloud``'s :class:`Columns`: the k-d tree's, nearest first)."""
    _, idx = columns.knn(points, k=min(k, len(cloud)))
    nb = _centred_neighbours(np.ascontiguousarray(cloud, np.float64),
                             idx.reshape(len(points), -1))
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    planarity = (w[:, 1] - w[:, 0]) / np.maximum(w[:, 2], 1e-12)
    return v[:, :, 0], planarity


@njit(cache=True, nogil=True)
def _centred_neighbours(cloud, idx):  # pragma: no cover
    """``near - near.mean(1, keepdims=True)`` of ``near = cloud[idx]`` (N, k, 3), with
    numpy's roundings (its mean over the neighbours sums them in order), without the
    gathered copy."""
    n, k = idx.shape
    out = np.empty((n, k, 3))
    for i in range(n):
        for a in range(3):
            total = cloud[idx[i, 0], a]
            for m in range(1, k):
                total += cloud[idx[i, m], a]
            mean = total / k
            for m in range(k):
                out[i, m, a] = cloud[idx[i, m], a] - mean
    return out


def refine_point_to_plane(src: np.ndarray, dst: np.ndarray, pose: np.ndarray,
                          iterations: int = 15, max_distance: float = 0.6,
                          planar: bool = False, columns: Columns | None = None) -> np.ndarray:
    """Robust (Geman-McClure) point-to-plane ICP of ``src`` onto ``dst`` from ``pose``.

    Each step linearises the rotation, solves the 6x6 normal equations of
    ``n_q . (R p + t - q)`` over correspondences within ``max_distance`` (shrinking to a
    third of it), and composes the update. Returns ``pose`` unchanged when fewer than 12
    usable correspondences exist. ``columns``: ``dst``'s :func:`cloud_columns`, when the
    caller has them; every neighbour query is asked of them (the nearest points, the
    normals' neighbours, the correspondences: a k-d tree's answers).
    """
    if len(src) < 12 or len(dst) < 12:
        return pose
    columns = cloud_columns(dst) if columns is None else columns
    # Normals only where they are needed: at pc2 points near the initially moved source.
    _, near = columns.knn(src @ pose[:3, :3].T + pose[:3, 3], k=1)
    need = np.zeros(len(dst), bool)
    need[near] = True
    need = np.flatnonzero(need)  # = np.unique(near)
    normals = np.zeros((len(dst), 3))
    planarity = np.zeros(len(dst))
    normals[need], planarity[need] = _normals_at(dst[need], dst, columns)
    pose = pose.copy()
    for it in range(iterations):
        dist = max_distance * (1.0 - (2.0 / 3.0) * it / max(1, iterations - 1))
        moved = src @ pose[:3, :3].T + pose[:3, 3]
        # = tree.query(moved, 1, distance_upper_bound=dist); hints: the last matches
        d, j = columns.nearest(moved, dist, near)
        near = j
        # the residuals and Jacobian rows of the matches on planar points
        r, jac, cols = _plane_rows(moved, d, j, planarity, normals, dst, 0.3, planar)
        # planar: unknowns yaw, tx, ty, tz, in the layout numpy's column pick gives them
        # (column-major; the normal equations' products depend on it)
        jac = cols.T if planar else jac
        if len(r) < 12:
            break
        kernel = dist / 3.0
        w = (kernel ** 2 / (kernel + r ** 2)) ** 2 / kernel ** 2
        x = np.linalg.solve((jac * w[:, None]).T @ jac + 1e-9 * np.eye(jac.shape[1]),
                            -(jac.T @ (w * r)))
        if planar:
            x = np.array([0.0, 0.0, x[0], x[1], x[2], x[3]])
        ax, ay, az = x[:3]
        rot = np.array([[1.0, -az, ay], [az, 1.0, -ax], [-ay, ax, 1.0]])
        u, _, vt = np.linalg.svd(rot)
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = u @ vt, x[3:]
        pose = step @ pose
        if np.linalg.norm(x) < 1e-6:
            break
    return pose


@njit(cache=True, nogil=True)
def _plane_rows(moved, d, j, planarity, normals, dst, floor, planar):  # pragma: no cover
    """Per match of :func:`refine_point_to_plane` (a finite distance ``d`` to the point
    ``j``, whose ``planarity`` exceeds ``floor``), in order: the point-to-plane residual
    ``((p - q) * n).sum(1)`` and the Jacobian row ``[p x n, n]`` (and, when ``planar``,
    ``[(p x n)_z, n]`` column by column), with numpy's roundings (its sum of three adds
    them in order, its cross product rounds each product), in one pass without the
    gathered copies."""
    rows = 0
    for i in range(len(d)):
        if np.isfinite(d[i]) and planarity[j[i]] > floor:
            rows += 1
    r = np.empty(rows)
    jac = np.empty((rows, 6))
    cols = np.empty((4, rows))  # the planar rows, column by column (numpy's jac[:, [...]])
    k = 0
    for i in range(len(d)):
        if not (np.isfinite(d[i]) and planarity[j[i]] > floor):
            continue
        p0, p1, p2 = moved[i, 0], moved[i, 1], moved[i, 2]
        n0, n1, n2 = normals[j[i], 0], normals[j[i], 1], normals[j[i], 2]
        e0 = (p0 - dst[j[i], 0]) * n0
        e1 = (p1 - dst[j[i], 1]) * n1
        e2 = (p2 - dst[j[i], 2]) * n2
        r[k] = (e0 + e1) + e2
        c2 = p0 * n1 - p1 * n0
        if planar:
            cols[0, k], cols[1, k], cols[2, k], cols[3, k] = c2, n0, n1, n2
        else:
            jac[k, 0], jac[k, 1], jac[k, 2] = p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, c2
            jac[k, 3], jac[k, 4], jac[k, 5] = n0, n1, n2
        k += 1
    return r, jac, cols


def inlier_share(a: np.ndarray, columns: Columns, distance: float) -> float:
    """Share of points of ``a`` closer than ``distance`` to a point of the cloud of
    ``columns`` (its :func:`cloud_columns`: a k-d tree's bounded query's answers)."""
    if len(a) == 0:
        return 0.0
    return float(columns.any_within(a, distance).mean())



def _sane(pose: np.ndarray, s: OdometrySettings) -> bool:
    """A finite pose within the step and turn a car makes between two scans."""
    turn = np.degrees(abs(np.arctan2(pose[1, 0], pose[0, 0])))
    return bool(np.isfinite(pose).all() and np.linalg.norm(pose[:3, 3]) <= s.max_translation
                and turn <= s.max_yaw_deg)


def _probe(points: np.ndarray, s: OdometrySettings) -> np.ndarray:
    """A fixed random subset of ``points`` the residual is measured on."""
    if len(points) <= s.probe_points:
        return points
    return points[_probe_rows(len(points), s.probe_points, s.seed)]


@functools.lru_cache(maxsize=64)
def _probe_rows(n: int, count: int, seed: int) -> np.ndarray:
    """The rows :func:`_probe` picks of ``n`` points (a function of ``n`` alone for given
    settings: drawn once per cloud size, ~0.3 ms a draw of 2000 of 27k rows), ascending:
    in the scan's order, whose neighbouring points are near each other (what
    :meth:`Columns.any_within` tries first); a share does not depend on the order."""
    pick = np.sort(np.random.default_rng(seed).choice(n, count, replace=False))
    pick.flags.writeable = False
    return pick


def ego_pose(pc1: np.ndarray, pc2: np.ndarray, settings: OdometrySettings | None = None,
             planar: bool = True) -> tuple[np.ndarray, bool]:
    """(4x4 ego pose, converged) of one pair by :func:`register_pair`, checked for sanity.

    A step beyond ``max_translation`` / ``max_yaw_deg``, or a pose that leaves fewer than
    ``min_inlier_share`` of pc1 points within ``inlier_distance`` of pc2, counts as not
    converged and gives the identity (no ego motion assumed).
    """
    pose, ok, _ = _per_pair(pc1, pc2, settings or OdometrySettings(), planar, None)
    return pose, ok


def _per_pair(pc1, pc2, s: OdometrySettings, planar: bool,
              columns2: Columns | None) -> tuple[np.ndarray, bool, float]:
    p1, p2 = np.asarray(pc1, np.float64)[:, :3], np.asarray(pc2, np.float64)[:, :3]
    if len(p1) < MIN_POINTS or len(p2) < MIN_POINTS:
        return np.eye(4), False, 0.0
    columns2 = cloud_columns(p2) if columns2 is None else columns2
    pose = register_pair(p1, p2, s.voxel, s.coarse_distance, s.fine_distance, planar=planar,
                         refine_iterations=s.refine_iterations, columns=columns2)
    share = inlier_share(_transform(_probe(p1, s), pose), columns2, s.inlier_distance) \
        if _sane(pose, s) else 0.0
    if share < s.min_inlier_share:
        return np.eye(4), False, share
    return pose, True, share


class Odometry:
    """Ego motion of consecutive pairs of one sequence (see the module docstring).

    :meth:`register` takes each pair ``(pc1, pc2)``; when ``pc1`` holds the same points as
    the previous call's ``pc2``, the pair continues the sequence (odometry); when ``pc1``
    is where the last motion takes that ``pc2`` (a pair skipped in between), it resumes
    the chain from the last motion; otherwise it starts one (per pair). After each call
    :attr:`last_status` is ``"odometry"``, ``"resumed"`` (after a gap), ``"per-pair"``
    (no previous pair), ``"reinitialised"`` (the odometry residual showed a jump;
    registered per pair) or ``"failed"`` (no pose found: identity), and
    :attr:`last_inlier_share` the residual measure. :meth:`reset` forgets the motion: the
    next pair is registered per pair.

    Args:
        planar: solve x, y, z and yaw (roll, pitch 0), for clouds without ground (see
            :func:`register_pair`).
    """

    def __init__(self, settings: OdometrySettings | None = None, planar: bool = False):
        # KISS-ICP's modules load here, once, rather than inside the first pair's timing.
        import kiss_icp.config  # noqa: F401
        import kiss_icp.mapping  # noqa: F401
        import kiss_icp.registration  # noqa: F401
        import kiss_icp.threshold  # noqa: F401
        import kiss_icp.voxelization  # noqa: F401
        load_kernels()  # and the numba kernels of the neighbour queries and refinement
        one = np.zeros((1, 3))
        _centred_neighbours(one, np.zeros((1, 1), np.int64))
        for flag in (False, True):
            _plane_rows(one, np.zeros(1), np.zeros(1, np.int64), np.ones(1), one, one, 0.3,
                        flag)
        self.settings = settings or OdometrySettings()
        self.planar = planar
        self.reset()

    def reset(self) -> None:
        """Forget the sequence: the next pair is registered per pair."""
        self._last: np.ndarray | None = None  # the previous pair's pc2
        self._threshold = None
        self._delta = np.eye(4)  # the last motion (pc2's pose in pc1's frame): the prior
        self._shares: list[float] = []  # inlier shares of the chain's latest pairs
        self._downsampled: tuple[np.ndarray, tuple] | None = None  # (cloud, its _down)
        self.last_status = "none"
        self.last_inlier_share = float("nan")

    def continues(self, pc1: np.ndarray) -> bool:
        """Whether ``pc1`` is the previous pair's second cloud (the sequence goes on)."""
        p1 = np.asarray(pc1, np.float64)[:, :3]
        return self._last is not None and self._last.shape == p1.shape \
            and bool(np.array_equal(self._last, p1))

    def _expected(self) -> float:
        """The share below which a pair's residual says the ego jumped: ``jump_ratio`` of
        the mean share of the chain's last ``jump_window`` pairs (a mean, as the share of a
        ground-free cloud swings with the traffic in it: 0.53-0.73 from pair to pair on a
        simulated two-way road), and at least ``min_inlier_share``."""
        s = self.settings
        return max(s.min_inlier_share, s.jump_ratio * float(np.mean(self._shares)))

    def _follows(self, p1: np.ndarray) -> bool:
        """Whether ``p1`` is the scan after the previous pair's pc2 at the last motion (a
        pair in between never reached the odometry): that pc2, moved by the last pair's
        pose, lands on ``p1`` with a share the jump test accepts. A lone pair (another
        drive, a scan split in halves) does not, and is registered per pair."""
        s = self.settings
        if self._threshold is None or self._last is None:
            return False
        moved = _transform(_probe(self._last, s), np.linalg.inv(self._delta))
        return inlier_share(moved, cloud_columns(p1), s.inlier_distance) >= self._expected()

    def register(self, pc1: np.ndarray, pc2: np.ndarray,
                 columns2: Columns | None = None) -> tuple[np.ndarray, bool]:
        """(4x4 pose ``T`` with ``T p1 ~ p2`` for the static scene, found).

        ``columns2``: pc2's :func:`cloud_columns`, when the caller has them (every query of
        pc2 is asked of them). Not found: the identity.
        """
        s = self.settings
        p1, p2 = np.asarray(pc1, np.float64)[:, :3], np.asarray(pc2, np.float64)[:, :3]
        if len(p1) < MIN_POINTS or len(p2) < MIN_POINTS:
            self.reset()
            self.last_status = "failed"
            return np.eye(4), False
        columns2 = cloud_columns(p2) if columns2 is None else columns2
        status = "per-pair"
        chain = "odometry" if self.continues(p1) else "resumed" if self._follows(p1) \
            else None
        if chain is not None:
            # continuing, p1 holds the points of the last pc2: that array's map points
            # are already down-sampled (:meth:`_down` keeps them)
            pose, guess = self._track(self._last if chain == "odometry" else p1, p2)
            if s.odometry_refine_iterations:
                pose = self._refine(p1, p2, pose, columns2)
            share = inlier_share(_transform(_probe(p1, s), pose), columns2,
                                 s.inlier_distance) if _sane(pose, s) else 0.0
            if share >= self._expected():
                self._accept(p2, pose, share, chain, guess)
                return pose, True
            # A jump, or a scene that changed: the per-pair path decides by the residual.
            fresh, ok, fresh_share = _per_pair(p1, p2, s, self.planar, columns2)
            if share >= max(s.min_inlier_share, fresh_share):
                self._accept(p2, pose, share, chain, guess)
                return pose, True
            status = "reinitialised"
        pose, ok, share = _per_pair(p1, p2, s, self.planar, columns2) \
            if status == "per-pair" else (fresh, ok, fresh_share)
        if not ok:
            self.reset()
            self.last_status, self.last_inlier_share = "failed", share
            return pose, False
        self._start(p2, pose, share, status)
        return pose, True

    def _refine(self, p1: np.ndarray, p2: np.ndarray, pose: np.ndarray,
                columns2: Columns | None = None) -> np.ndarray:
        """The scan-to-scan point-to-plane refinement of the odometry pose (as per pair:
        point-to-point onto voxels is biased by the scans' different sampling)."""
        from kiss_icp.voxelization import voxel_down_sample

        return refine_point_to_plane(voxel_down_sample(p1, self.settings.refine_voxel), p2,
                                     pose,
                                     iterations=self.settings.odometry_refine_iterations,
                                     max_distance=self.settings.fine_distance,
                                     planar=self.planar, columns=columns2)

    def _down(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(map points at half the voxel, source points at 1.5 voxels), as KISS-ICP (kept
        for the last cloud asked: a pair's pc2 is its source, then the next pair's map)."""
        from kiss_icp.voxelization import voxel_down_sample

        if self._downsampled is not None and self._downsampled[0] is points:
            return self._downsampled[1]
        frame = voxel_down_sample(points, self.settings.voxel * 0.5)
        out = frame, voxel_down_sample(frame, self.settings.voxel * 1.5)
        self._downsampled = (points, out)
        return out

    def _track(self, p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pair pose, the prediction) of the next scan: KISS-ICP's robust ICP of pc2 onto
        a voxel map of pc1 from the constant-velocity prediction, with its adaptive
        threshold. The map holds pc1 alone, not KISS-ICP's trail of past scans: in a
        ground-free cloud a large share of the points move, and their trail in a map
        pulls the pose (measured on simulated two-way and highway roots, 19 and 58 pairs:
        the largest step error 7.3 and 6.8 cm with the trail, 4.3 and 6.1 cm without)."""
        from kiss_icp.mapping import VoxelHashMap
        from kiss_icp.registration import Registration

        s = self.settings
        vmap = VoxelHashMap(voxel_size=s.voxel, max_distance=s.max_range,
                            max_points_per_voxel=s.max_points_per_voxel)
        vmap.update(self._down(p1)[0], np.eye(4))
        _, source = self._down(p2)
        guess = self._delta
        sigma = self._threshold.get_threshold()
        reg = Registration(max_num_iterations=100, convergence_criterion=1e-4,
                           max_num_threads=1)
        moved = np.asarray(reg.align_points_to_map(
            points=source, voxel_map=vmap, initial_guess=guess,
            max_correspondance_distance=3.0 * sigma, kernel=sigma), np.float64)
        if self.planar:
            moved = _planar(moved)
        return np.linalg.inv(moved), guess

    def _accept(self, p2: np.ndarray, pose: np.ndarray, share: float, status: str,
                guess: np.ndarray | None) -> None:
        """Take ``pose`` as the pair's: the threshold learns its deviation from the
        prediction ``guess`` (None: no prediction), the motion is the next prior, the share
        joins the jump test's window."""
        moved = np.linalg.inv(pose)  # pc2's pose in pc1's frame
        if guess is not None:
            self._threshold.update_model_deviation(np.linalg.inv(guess) @ moved)
        self._delta = moved
        self._shares = (self._shares + [share])[-self.settings.jump_window:]
        self._last = p2
        self.last_status, self.last_inlier_share = status, share

    def _start(self, p2: np.ndarray, pose: np.ndarray, share: float, status: str) -> None:
        """A new chain from a per-pair pose: the threshold starts fresh and learns nothing
        (the pose is no prediction), the jump test's window holds this pair alone. After a
        jump the prior stays the motion before it (a dropped frame or a teleport is no
        velocity); a new sequence takes this pair's."""
        from kiss_icp.config import KISSConfig
        from kiss_icp.threshold import AdaptiveThreshold

        s = self.settings
        config = KISSConfig()
        config.data.max_range = s.max_range
        config.adaptive_threshold.initial_threshold = s.initial_threshold
        config.adaptive_threshold.min_motion_th = s.min_motion
        self._threshold = AdaptiveThreshold(config)
        prior = self._delta
        self._shares = []
        self._accept(p2, pose, share, status, None)
        if status == "reinitialised":
            self._delta = prior
