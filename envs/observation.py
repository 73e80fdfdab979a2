"""Observation modes of the LiDAR traffic envs (config key ``observation``).

- ``points``: the raw scan, ``{"points": (P, 4) float32 zero-padded, "count": (1,) int64}``.
- ``bev``: a bird's-eye image ``(3, H, W) uint8`` for CNN policies (:func:`bev_image`).
- ``truth``: highway-env-Kinematics-like rows of the ego and its K nearest labelled
  objects from ground truth (:func:`object_rows`).

The ``tracks`` mode (the same rows from a tracker on simulated detections) lives in
``flowmot.rl``: envs does not import the trackers. Every array is in the LiDAR frame
(x forward, y left, z up), so a car in the lane to the ego's left has y > 0.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

OBSERVATION_MODES = ("points", "bev", "truth")
OBJECT_FEATURES = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h")
SPEED_NORM = 40.0  # [m/s] velocities are divided by this when normalised
BEV_CHANNELS = ("occupancy", "height", "ground")
BEV_HEIGHT_MAX = 4.0  # [m] above the ground, maps to 255


def points_space(n_rays: int, reach: float) -> spaces.Dict:
    """Space of the ``points`` mode for a sensor of ``n_rays`` rays reaching ``reach`` m."""
    low = np.array([-reach, -reach, -reach, 0.0], dtype=np.float32)
    high = np.array([reach, reach, reach, 1.0], dtype=np.float32)
    return spaces.Dict({
        "points": spaces.Box(np.tile(low, (n_rays, 1)), np.tile(high, (n_rays, 1)),
                             dtype=np.float32),
        "count": spaces.Box(0, n_rays, shape=(1,), dtype=np.int64),
    })


def padded_points(points: np.ndarray, n_rays: int) -> dict[str, np.ndarray]:
    """The ``points`` observation: the scan zero-padded to ``n_rays`` rows and its count."""
    out = np.zeros((n_rays, 4), dtype=np.float32)
    out[: len(points)] = points
    return {"points": out, "count": np.array([len(points)], dtype=np.int64)}


def bev_space(cells: int) -> spaces.Box:
    """Space of the ``bev`` mode: ``(3, cells, cells)`` uint8, channel first."""
    return spaces.Box(0, 255, shape=(len(BEV_CHANNELS), cells, cells), dtype=np.uint8)


def bev_image(points: np.ndarray, ground: np.ndarray, ground_z: float, half_extent: float,
              cells: int) -> np.ndarray:
    """Bird's-eye image of a scan, ego at the centre.

    Row 0 is the far front (x = +half_extent), column 0 the far left (y =
    +half_extent), so the picture is the top view seen with the ego driving up
    the page. Channels: 0 non-ground points per cell (x64, clipped at 255), 1 the
    highest non-ground point above the ground (0..4 m -> 0..255), 2 ground points
    seen (255 where any).
    """
    image = np.zeros((len(BEV_CHANNELS), cells, cells), dtype=np.uint8)
    size = 2.0 * half_extent / cells
    near = (np.abs(points[:, 0]) < half_extent) & (np.abs(points[:, 1]) < half_extent)
    xyz, ground = np.asarray(points[near, :3], dtype=np.float64), ground[near]
    row = np.clip(np.floor((half_extent - xyz[:, 0]) / size).astype(np.int64), 0, cells - 1)
    col = np.clip(np.floor((half_extent - xyz[:, 1]) / size).astype(np.int64), 0, cells - 1)
    flat = row * cells + col
    obstacle = flat[~ground]
    counts = np.bincount(obstacle, minlength=cells * cells)
    image[0] = np.minimum(counts * 64, 255).reshape(cells, cells)
    if len(obstacle):  # highest point per cell: sort by cell, reduce each run
        above = np.clip((xyz[~ground, 2] - ground_z) / BEV_HEIGHT_MAX, 0.0, 1.0)
        order = np.argsort(obstacle, kind="stable")
        sorted_cells = obstacle[order]
        starts = np.flatnonzero(np.r_[True, sorted_cells[1:] != sorted_cells[:-1]])
        height = np.zeros(cells * cells)
        height[sorted_cells[starts]] = np.maximum.reduceat(above[order], starts)
        image[1] = np.round(height * 255).reshape(cells, cells)
    seen = np.bincount(flat[ground], minlength=cells * cells) > 0
    image[2] = np.where(seen, 255, 0).reshape(cells, cells)
    return image


def objects_space(count: int, normalize: bool = True, max_range: float = 1.0) -> spaces.Box:
    """Space of the ``truth`` (and ``tracks``) mode: ``(1 + count, 7)`` float32.

    Normalised rows are in [-1, 1]. Raw rows (``normalize=False``): presence in
    [0, 1], x and y in [-max_range, max_range] m, velocities unbounded [m/s] (an
    object's motion relative to the ego has no fixed limit), cos and sin in [-1, 1].
    """
    shape = (1 + count, len(OBJECT_FEATURES))
    if normalize:
        return spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)
    reach, inf = float(max_range), np.inf
    low = np.array([0.0, -reach, -reach, -inf, -inf, -1.0, -1.0], dtype=np.float32)
    high = np.array([1.0, reach, reach, inf, inf, 1.0, 1.0], dtype=np.float32)
    return spaces.Box(np.tile(low, (shape[0], 1)), np.tile(high, (shape[0], 1)),
                      dtype=np.float32)


def object_rows(boxes: np.ndarray, velocities: np.ndarray, ego_speed: float, count: int,
                max_range: float, normalize: bool = True) -> np.ndarray:
    """Rows ``(1 + count, 7)`` ``[presence, x, y, vx, vy, cos h, sin h]``, LiDAR frame.

    Row 0 is the ego (at the origin, heading 0, ``vx`` = its speed); then the
    ``count`` objects nearest to the sensor within ``max_range`` (closest first),
    zero rows where there are fewer. ``velocities`` of objects are relative to the
    ego (their motion as the sensor sees it). With ``normalize``, x and y are
    divided by ``max_range`` and velocities by :data:`SPEED_NORM`, all clipped
    to [-1, 1] (highway-env's Kinematics convention).

    Args:
        boxes: ``(M, 7)`` LiDAR-frame boxes; velocities: ``(M, >=2)`` [m/s].
    """
    rows = np.zeros((1 + count, len(OBJECT_FEATURES)), dtype=np.float64)
    rows[0] = (1.0, 0.0, 0.0, ego_speed, 0.0, 1.0, 0.0)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    distance = np.linalg.norm(boxes[:, :2], axis=1)
    near = np.flatnonzero(distance <= max_range)
    near = near[np.argsort(distance[near], kind="stable")][:count]
    k = len(near)
    rows[1:1 + k, 0] = 1.0
    rows[1:1 + k, 1:3] = boxes[near, :2]
    rows[1:1 + k, 3:5] = np.asarray(velocities, dtype=np.float64)[near, :2]
    rows[1:1 + k, 5] = np.cos(boxes[near, 6])
    rows[1:1 + k, 6] = np.sin(boxes[near, 6])
    if normalize:
        rows[:, 1:3] /= max_range
        rows[:, 3:5] /= SPEED_NORM
        rows = np.clip(rows, -1.0, 1.0)
    return rows.astype(np.float32)
