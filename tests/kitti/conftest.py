"""Shared fixtures and generators for the KITTI I/O tests (nothing downloaded)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from flowmot.kitti import Calib, default_calib


def random_boxes_lidar(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random LiDAR-frame boxes in front of the sensor, all sizes > 0."""
    boxes = np.empty((n, 7))
    boxes[:, 0] = rng.uniform(2.0, 60.0, n)
    boxes[:, 1] = rng.uniform(-20.0, 20.0, n)
    boxes[:, 2] = rng.uniform(-2.0, 1.0, n)
    boxes[:, 3] = rng.uniform(0.3, 12.0, n)
    boxes[:, 4] = rng.uniform(0.3, 3.0, n)
    boxes[:, 5] = rng.uniform(0.5, 4.0, n)
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return boxes


def random_calib(rng: np.random.Generator, tilt_deg: float = 10.0) -> Calib:
    """The default rig with a general rotation (all axes, up to ``tilt_deg``) in
    Tr_velo_cam, a non-identity R_rect and random translations."""
    base = default_calib()
    perturb = Rotation.from_rotvec(rng.normal(size=3) * np.deg2rad(tilt_deg) / 2).as_matrix()
    tr = base.Tr_velo_cam.copy()
    tr[:, :3] = perturb @ tr[:, :3]
    tr[:, 3] = rng.uniform(-0.5, 0.5, 3)
    r_rect = Rotation.from_rotvec(rng.normal(size=3) * 0.01).as_matrix()
    tr_imu = np.concatenate(
        [Rotation.from_rotvec(rng.normal(size=3) * 0.02).as_matrix(), rng.normal(size=(3, 1))],
        axis=1,
    )
    p2 = base.P2.copy()
    p2[:, 3] = rng.normal(size=3) * [40.0, 1.0, 0.01]
    return Calib(
        P2=p2, R_rect=r_rect, Tr_velo_cam=tr, Tr_imu_velo=tr_imu, P0=base.P0, P1=base.P1, P3=base.P3
    )
