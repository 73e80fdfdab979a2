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
    """``points @ rot.T + trans`` as float64, ``(N, 3)`` (a column-major view).

    Written column by column on purpose: numpy's ``@`` on (N, 3) x (3, 3) goes through
    multi-threaded OpenBLAS, which measures 5-20x slower on a shared 2-core CPU (thread
    contention) than these element-wise loops over contiguous columns.
    """
    p = np.asarray(points)
    x, y, z = (p[:, k].astype(np.float64) for k in range(3))
    out = np.empty((3, len(p)))
    tmp = np.empty(len(p))
    for k in range(3):
        np.multiply(x, rot[k, 0], out=out[k])
        out[k] += np.multiply(y, rot[k, 1], out=tmp)
        out[k] += np.multiply(z, rot[k, 2], out=tmp)
        out[k] += trans[k]
    return out.T
