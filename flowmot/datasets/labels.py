"""KITTI label fields of simulated objects: camera view, truncation, occlusion.

- **In view**: KITTI labels only objects seen by the left colour camera; an
  object is kept when its projected 3D box overlaps the image
  (:func:`flowmot.kitti.image_boxes`); the exporter also asks for a range and
  a point count (:mod:`flowmot.datasets.export`).
- **Truncation** (KITTI tracking: integer 0/1/2): the share of the box's
  volume, sampled on a 5x5x5 grid, that projects outside the image or lies
  behind the camera; < 5% -> 0, < 50% -> 1, else 2.
- **Occlusion** (0 visible, 1 partly, 2 largely occluded, 3 unknown): from the
  fraction of the object the LiDAR sees. Every beam of the scan whose ray
  passes through the object's box either returns from the object, returns
  from something nearer (an occluder), or goes on to the ground (it slipped
  past the car shape inside the box). The visible fraction is own returns /
  (own + occluded returns): >= 0.8 -> 0, >= 0.3 -> 1, else 2; no beam through
  the box -> 3.
"""

from __future__ import annotations

import numpy as np

from flowmot.boxes import box_corners
from flowmot.kitti import Calib, image_boxes

_GRID = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)


def truncation_levels(boxes_lidar: np.ndarray, calib: Calib) -> tuple[np.ndarray, np.ndarray]:
    """KITTI truncation level ``(M,)`` int64 and the truncated fraction ``(M,)``."""
    boxes = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    if len(boxes) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    local = _GRID[None] * boxes[:, None, 3:6]
    pts = np.empty_like(local)
    pts[..., 0] = boxes[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    pts[..., 1] = boxes[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    pts[..., 2] = boxes[:, None, 2] + local[..., 2]
    flat = pts.reshape(-1, 3)
    uvw = np.concatenate([flat, np.ones((len(flat), 1))], axis=1) @ calib.lidar_to_image.T
    depth = uvw[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[:, 0] / depth, uvw[:, 1] / depth
    width, height = calib.image_size
    inside = (depth > 0.1) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    fraction_out = 1.0 - inside.reshape(len(boxes), -1).mean(axis=1)
    level = np.where(fraction_out < 0.05, 0, np.where(fraction_out < 0.5, 1, 2))
    return level.astype(np.int64), fraction_out


def visible_fractions(boxes_lidar: np.ndarray, track_ids: np.ndarray, ray_dirs: np.ndarray,
                      n_beams: int, scan_instance: np.ndarray, scan_range: np.ndarray,
                      scan_ray_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per object: LiDAR-visible fraction ``(M,)`` (NaN when no beam crosses its box) and
    the number of beams through the box ``(M,)``.

    Args:
        boxes_lidar: ``(M, 7)`` boxes in the sensor frame.
        track_ids: ``(M,)`` instance id of each box in the scan.
        ray_dirs: ``(R, 3)`` unit ray directions of the sensor, azimuth-major.
        n_beams: beams per azimuth step.
        scan_instance, scan_range, scan_ray_index: per point of the scan, its instance id,
            measured range and ray index (``azimuth_index * n_beams + ring``).
    """
    boxes = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    n_rays = len(ray_dirs)
    ray_inst = np.full(n_rays, -2, dtype=np.int64)  # -2: no return
    ray_range = np.full(n_rays, np.inf)
    ray_inst[scan_ray_index] = scan_instance
    ray_range[scan_ray_index] = scan_range
    n_az = n_rays // n_beams
    dirs = ray_dirs.reshape(n_az, n_beams, 3)
    azimuth_of_step = np.arctan2(dirs[:, 0, 1], dirs[:, 0, 0])
    elevation_of_beam = np.arcsin(np.clip(dirs[0, :, 2], -1, 1))
    fractions = np.full(len(boxes), np.nan)
    crossing = np.zeros(len(boxes), dtype=np.int64)
    corners = box_corners(boxes) if len(boxes) else np.zeros((0, 8, 3))
    for k, box in enumerate(boxes):
        az = np.arctan2(corners[k, :, 1], corners[k, :, 0])
        if np.ptp(az) > np.pi:  # straddles the +-pi seam (behind the sensor)
            az = np.mod(az, 2 * np.pi)
        el = np.arctan2(corners[k, :, 2], np.hypot(corners[k, :, 0], corners[k, :, 1]))
        az_rel = np.mod(azimuth_of_step - az.min() + np.pi, 2 * np.pi) - np.pi
        steps = np.flatnonzero((az_rel >= 0) & (az_rel <= np.ptp(az)))
        beams = np.flatnonzero((elevation_of_beam >= el.min()) & (elevation_of_beam <= el.max()))
        if len(steps) == 0 or len(beams) == 0:
            continue
        ray_idx = (steps[:, None] * n_beams + beams[None, :]).reshape(-1)
        t_enter, hit = _slab_entry(box, ray_dirs[ray_idx])
        ray_idx, t_enter = ray_idx[hit], t_enter[hit]
        crossing[k] = len(ray_idx)
        if len(ray_idx) == 0:
            continue
        inst, rng = ray_inst[ray_idx], ray_range[ray_idx]
        own = inst == track_ids[k]
        occluded = ~own & (inst != -2) & (rng < t_enter - 0.05) & (inst != -3)
        total = own.sum() + occluded.sum()
        if total:
            fractions[k] = own.sum() / total
    return fractions, crossing


def _slab_entry(box: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry distance of rays from the origin into an oriented box, and a hit mask."""
    c, s = np.cos(box[6]), np.sin(box[6])
    origin = -np.array([c * box[0] + s * box[1], -s * box[0] + c * box[1], box[2]])
    local = np.stack([c * dirs[:, 0] + s * dirs[:, 1], -s * dirs[:, 0] + c * dirs[:, 1],
                      dirs[:, 2]], axis=1)
    half = box[3:6] / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - origin) / local
        t2 = (half - origin) / local
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_far >= np.maximum(t_near, 0.0)) & np.isfinite(t_near)
    return np.maximum(t_near, 0.0), hit


def occlusion_levels(fractions: np.ndarray) -> np.ndarray:
    """KITTI occlusion level of visible fractions (NaN -> 3 unknown)."""
    f = np.asarray(fractions, dtype=np.float64)
    level = np.where(f >= 0.8, 0, np.where(f >= 0.3, 1, 2))
    return np.where(np.isnan(f), 3, level).astype(np.int64)


def in_camera_view(boxes_lidar: np.ndarray, calib: Calib) -> tuple[np.ndarray, np.ndarray]:
    """2D boxes ``(M, 4)`` and whether each box appears in the image ``(M,)``."""
    return image_boxes(boxes_lidar, calib)
