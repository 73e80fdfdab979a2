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
