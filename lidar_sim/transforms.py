"""Small pose helpers (world frame right-handed, z up)."""

from __future__ import annotations

import numpy as np


def sensor_pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """World-from-sensor ``(4, 4)`` pose of a level sensor at (x, y, z) heading ``yaw``.

    Typical use: ``sensor_pose(ego_x, ego_y, ego_yaw, ground_z + spec.mount_height)``.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = [x, y, z]
    return pose


def apply_rigid(rot: np.ndarray, trans: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points @ rot.T + trans`` as float64, ``(N, 3)``.

    Written column by column on purpose: numpy's ``@`` on (N, 3) x (3, 3) goes through
    multi-threaded OpenBLAS, which on a small shared machine was measured 5-20x slower
    (thread contention) than these element-wise loops.
    """
    p = np.asarray(points)
    out = np.empty((len(p), 3), np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    for k in range(3):
        out[:, k] = x * rot[k, 0]
        out[:, k] += y * rot[k, 1]
        out[:, k] += z * rot[k, 2]
        out[:, k] += trans[k]
    return out
