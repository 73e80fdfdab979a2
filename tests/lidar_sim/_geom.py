"""Independent geometry references for the lidar_sim tests (no lidar_sim code used)."""

import numpy as np


def to_world(pose, pts):
    pts = np.asarray(pts, np.float64)
    return pts @ pose[:3, :3].T + pose[:3, 3]


def box_local(box, pts_world):
    c, s = np.cos(box[6]), np.sin(box[6])
    d = np.asarray(pts_world, np.float64) - box[:3]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)


def box_surface_distance(box, pts_world):
    """Signed distance-like value: 0 on the surface, > 0 outside, < 0 inside (L-inf)."""
    q = np.abs(box_local(box, pts_world)) - np.asarray(box[3:6]) / 2
    return q.max(axis=1)


def pose(x, y, z, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[:3, 3] = [x, y, z]
    return t


def slab_first_hit(origin, dirs, boxes, ground_z=None):
    """Brute-force first hit of rays (world) on oriented boxes and a ground plane.

    Returns (t, label) with label = box index, -2 ground, -1 miss; t = inf on miss.
    """
    n = len(dirs)
    best_t = np.full(n, np.inf)
    label = np.full(n, -1)
    for k, b in enumerate(boxes):
        c, s = np.cos(b[6]), np.sin(b[6])
        rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        o = rt @ (origin - b[:3])
        d = dirs @ rt.T
        half = np.asarray(b[3:6]) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o) / d
            t2 = (half - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        t_enter = np.where(tmin > 0, tmin, tmax)  # inside the box: exit face
        hit = (tmax >= np.maximum(tmin, 0)) & (t_enter > 0) & (t_enter < best_t)
        best_t[hit] = t_enter[hit]
        label[hit] = k
    if ground_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = (ground_z - origin[2]) / dirs[:, 2]
        hit = (tg > 0) & (tg < best_t)
        best_t[hit] = tg[hit]
        label[hit] = -2
    return best_t, label
