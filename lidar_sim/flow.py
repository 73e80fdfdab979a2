"""Exact rigid scene flow between two scene states.

For a point p of scan t (sensor frame t) on actor k, with actor k's box
``(c0, yaw0)`` in scene t and ``(c1, yaw1)`` in scene t+1 (world frame):

    p_w  = S_t p                              # S = world-from-sensor pose
    p_w' = c1 + Rz(yaw1 - yaw0) (p_w - c0)    # the same surface point at t+1
    flow = S_{t+1}^-1 p_w' - p                # docs/architecture.md: lands in sensor frame t+1

Ground and structure points (instance -1) are static in the world: p_w' = p_w, so their
flow is pure ego motion. With ``compensate_ego=True`` the flow is
``S_t^-1 p_w' - p``: object motion only, frame-t axes, zero for static points.

Motion comes from the two box poses only, never from a velocity.

Rolling-shutter scans (``scan.deskewed`` set, see :mod:`lidar_sim.rolling`): the
de-skewed point is moved, and the flow is measured from the point as reported, so
``points + flow`` is still the surface point's place at t+1 in sensor frame t+1.

Fallback for actors missing from ``scene_t1`` (they left the scene): their points are
treated as static in the world (zero object motion, finite flow), and
``return_valid=True`` reports them as invalid so callers can drop or mask them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lidar_sim.errors import LidarSimError
from lidar_sim.scan import Scan, check_pose
from lidar_sim.scene import Scene


def _rigid_motions(scene_t: Scene, scene_t1: Scene, ids: np.ndarray):
    """Per actor id: yaw change (K,), box centres at t and t+1 (K, 3), presence (K,)."""
    dyaw = np.zeros(len(ids))
    c0 = np.zeros((len(ids), 3))
    c1 = np.zeros((len(ids), 3))
    present = np.zeros(len(ids), bool)
    for k, aid in enumerate(ids):
        a0 = scene_t.get(aid)
        if a0 is None:
            raise LidarSimError(f"scan has points of actor {aid}, which is not in scene_t")
        a1 = scene_t1.get(aid)
        c0[k] = a0.box[:3]
        if a1 is None:
            c1[k] = a0.box[:3]  # fallback: static in the world
            continue
        dyaw[k] = a1.box[6] - a0.box[6]
        c1[k] = a1.box[:3]
        present[k] = True
    return dyaw, c0, c1, present


def scene_flow(
    scan: Scan,
    scene_t: Scene,
    scene_t1: Scene,
    sensor_pose_t: np.ndarray,
    sensor_pose_t1: np.ndarray,
    compensate_ego: bool = False,
    return_valid: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Ground-truth scene flow of the points of ``scan`` (cast in ``scene_t``).

    Args:
        scan: scan taken at ``sensor_pose_t`` in ``scene_t``.
        scene_t, scene_t1: the scene at the two times (actors matched by ``actor_id``).
        sensor_pose_t, sensor_pose_t1: ``(4, 4)`` world-from-sensor poses.
        compensate_ego: False (default) gives flow into sensor frame t+1 (includes ego
            motion, docs/architecture.md's convention); True gives object motion only, frame-t axes.
        return_valid: also return an ``(N,)`` bool mask, False for points of actors
            missing from ``scene_t1`` (whose flow falls back to static).

    Returns:
        ``(N, 3)`` float32 flow (and the valid mask when asked).
    """
    if not isinstance(scan, Scan):
        raise LidarSimError(f"scan must be a lidar_sim.Scan, got {type(scan).__name__}")
    pose_t = check_pose(sensor_pose_t, "sensor_pose_t")
    pose_t1 = check_pose(sensor_pose_t1, "sensor_pose_t1")
    # Rolling-shutter scans: move the de-skewed point (reference time), then measure the
    # flow from the point as reported.
    p_s = scan.points[:, :3] if scan.deskewed is None else scan.deskewed
    target = pose_t if compensate_ego else pose_t1
    inv_target = np.eye(4)
    inv_target[:3, :3] = target[:3, :3].T
    inv_target[:3, 3] = -(target[:3, :3].T @ target[:3, 3])
    # Every point moves by one rigid map from sensor frame t to the target frame: the ego
    # motion target^-1 S_t for static points, target^-1 M_k S_t for the points of actor k
    # (M_k its box motion). The maps are composed in float64 (world coordinates reach
    # kilometres and cancel there); applied to sensor-frame points (within max_range) in
    # float32, they add float32 rounding to the flow, as the output has anyway.
    rel = inv_target @ pose_t
    n_pts = len(p_s)
    valid = np.ones(n_pts, bool)
    which = np.zeros(n_pts, np.int32)  # 0: static (ego motion); 1 + k: the k-th actor id
    maps = rel[None]
    on_actor = np.flatnonzero(scan.instance >= 0)
    if len(on_actor):
        inst = np.take(scan.instance, on_actor)
        ids = np.unique(inst)
        k = np.searchsorted(ids, inst)
        dyaw, c0, c1, present = _rigid_motions(scene_t, scene_t1, ids)
        maps = np.empty((len(ids) + 1, 4, 4))
        maps[0] = rel
        for m in range(len(ids)):
            if not present[m]:  # fallback: static in the world
                maps[m + 1] = rel
                continue
            c, s = np.cos(dyaw[m]), np.sin(dyaw[m])
            motion = np.eye(4)
            motion[:2, :2] = [[c, -s], [s, c]]
            motion[:3, 3] = c1[m] - motion[:3, :3] @ c0[m]
            maps[m + 1] = inv_target @ (motion @ pose_t)
        which[on_actor] = k + 1
        valid[on_actor] = present[k]
    flow = np.empty((n_pts, 3), np.float32)
    _apply(_minus_identity(maps), np.asarray(p_s, np.float32), which, flow)

    if scan.deskewed is not None:
        flow += scan.deskewed - scan.points[:, :3]
    return (flow, valid) if return_valid else flow


def _minus_identity(maps: np.ndarray) -> np.ndarray:
    """``(..., 3, 4)`` float32 rows of rigid 4x4 maps with the identity taken off (so that
    ``coef @ [p, 1]`` is the displacement ``map(p) - p``, without cancellation)."""
    out = np.array(maps[..., :3, :4], np.float64)
    out[..., [0, 1, 2], [0, 1, 2]] -= 1.0
    return out.astype(np.float32)


@njit(cache=True, nogil=True)
def _apply(coef: np.ndarray, xyz: np.ndarray, which: np.ndarray, out: np.ndarray) -> None:
    """``out[n, j] = coef[which[n], j] . (x, y, z, 1)`` in float32, point by point (``coef``
    (M, 3, 4) float32; ``xyz`` (N, >= 3) float32, strided rows allowed)."""
    for n in range(len(which)):
        c = coef[which[n]]
        x, y, z = xyz[n, 0], xyz[n, 1], xyz[n, 2]
        for j in range(3):
            out[n, j] = x * c[j, 0] + y * c[j, 1] + z * c[j, 2] + c[j, 3]
