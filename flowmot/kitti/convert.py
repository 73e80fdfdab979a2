"""LiDAR-frame boxes <-> KITTI camera-frame boxes, and 2D image boxes.

LiDAR box ``[x, y, z, l, w, h, yaw]`` (centre, see :mod:`flowmot.boxes`) and
KITTI camera box (``h, w, l``; ``location`` = bottom-face centre in the
rectified camera frame; ``rotation_y`` about camera y; ``alpha``) map as:

* ``location_cam = calib.lidar_to_cam(centre_lidar - (0, 0, h/2))``: the
  bottom centre is taken along the LiDAR z axis (the box's own vertical).
* ``rotation_y`` comes from the heading vector ``d = (cos yaw, sin yaw, 0)``
  rotated into the camera frame, ``d_cam = M d`` with ``M`` the rotation of
  ``R_rect @ Tr_velo_cam``: ``rotation_y = atan2(-d_cam_z, d_cam_x)``
  (KITTI's object x axis is ``Ry(ry) (1,0,0) = (cos ry, 0, -sin ry)``). For
  the usual axis-aligned rig this is ``rotation_y = -yaw - pi/2``. For a
  general rotation the inverse solves the same 2x2 linear relation exactly
  (``A (cos yaw, sin yaw) ∝ (cos ry, -sin ry)`` with ``A`` the x and z rows of
  ``M`` restricted to the LiDAR x-y plane), so the round trip
  LiDAR -> camera -> LiDAR is exact for any calib where ``A`` is invertible.
* ``alpha = rotation_y - atan2(x_cam, z_cam)`` of the location; both angles
  wrapped to [-pi, pi).

2D boxes: the 8 corners (:func:`flowmot.boxes.box_corners`) are projected
with ``P2 @ R_rect @ Tr_velo_cam``. Corners closer than ``NEAR_DEPTH`` metres
to camera 2 (or behind it) are **clipped in 3D**: the 12 box edges are cut at
depth ``NEAR_DEPTH`` and the cut points projected instead, so boxes that
straddle the camera plane still get a correct (clipped) 2D box. The result
is clipped to the image ``[0, W-1] x [0, H-1]``; a box with nothing in front
of the camera, or whose projection misses the image, is **not visible** and
gets ``[0, 0, 0, 0]``.
"""

from __future__ import annotations

import numpy as np

from flowmot.boxes import as_boxes, box_corners, wrap_angle
from flowmot.errors import InputError
from flowmot.kitti.calib import Calib

NEAR_DEPTH = 0.1  # metres in front of camera 2 below which corners are clipped

# The 12 edges of a box_corners() box: bottom ring, top ring, verticals.
_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def _heading_map(calib: Calib) -> np.ndarray:
    """2x2 ``A``: LiDAR heading (cos yaw, sin yaw) -> camera (d_x, d_z)."""
    rotation = calib.velo_to_cam[:3, :3]
    heading_map = rotation[[0, 2]][:, :2]
    if abs(np.linalg.det(heading_map)) < 1e-6:
        raise InputError(
            "calib: the LiDAR x-y plane is edge-on to the camera x-z plane, so rotation_y "
            "is undefined (R_rect @ Tr_velo_cam is far from a KITTI-like rig)"
        )
    return heading_map


def lidar_boxes_to_camera(
    boxes_lidar: np.ndarray, calib: Calib
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LiDAR-frame boxes ``(N, 7)`` -> KITTI camera boxes.

    Returns:
        ``(dims_hwl (N, 3), location_cam (N, 3) bottom centre, rotation_y (N,),
        alpha (N,))``, angles wrapped to [-pi, pi).
    """
    boxes = as_boxes(boxes_lidar, "boxes_lidar")
    bottom_lidar = boxes[:, 0:3].copy()
    bottom_lidar[:, 2] -= boxes[:, 5] / 2
    location_cam = calib.lidar_to_cam(bottom_lidar)
    heading = np.stack([np.cos(boxes[:, 6]), np.sin(boxes[:, 6])], axis=1) @ _heading_map(calib).T
    rotation_y = wrap_angle(np.arctan2(-heading[:, 1], heading[:, 0]))
    alpha = wrap_angle(rotation_y - np.arctan2(location_cam[:, 0], location_cam[:, 2]))
    dims_hwl = boxes[:, [5, 4, 3]].copy()
    return dims_hwl, location_cam, np.asarray(rotation_y), np.asarray(alpha)


def camera_boxes_to_lidar(
    dims_hwl: np.ndarray, location_cam: np.ndarray, rotation_y: np.ndarray, calib: Calib
) -> np.ndarray:
    """KITTI camera boxes -> LiDAR-frame boxes ``(N, 7)`` (centre, yaw wrapped).

    Sizes are not validated here (DontCare rows carry -1 placeholders); pass
    the result through :func:`flowmot.boxes.as_boxes` where real boxes are needed.
    """
    dims_hwl = np.asarray(dims_hwl, dtype=np.float64).reshape(-1, 3)
    location_cam = np.asarray(location_cam, dtype=np.float64).reshape(-1, 3)
    rotation_y = np.asarray(rotation_y, dtype=np.float64).reshape(-1)
    if not (len(dims_hwl) == len(location_cam) == len(rotation_y)):
        raise InputError(
            f"camera boxes: {len(dims_hwl)} dims, {len(location_cam)} locations and "
            f"{len(rotation_y)} rotations do not match"
        )
    out = np.zeros((len(dims_hwl), 7))
    out[:, 0:3] = calib.cam_to_lidar(location_cam)
    out[:, 2] += dims_hwl[:, 0] / 2
    out[:, 3:6] = dims_hwl[:, [2, 1, 0]]
    target = np.stack([np.cos(rotation_y), -np.sin(rotation_y)], axis=1)
    heading = target @ np.linalg.inv(_heading_map(calib)).T
    out[:, 6] = wrap_angle(np.arctan2(heading[:, 1], heading[:, 0]))
    return out


def observation_angle(location_cam: np.ndarray, rotation_y: np.ndarray) -> np.ndarray:
    """KITTI ``alpha = rotation_y - atan2(x_cam, z_cam)``, wrapped to [-pi, pi)."""
    location_cam = np.asarray(location_cam, dtype=np.float64).reshape(-1, 3)
    angle = np.asarray(rotation_y, dtype=np.float64) - np.arctan2(
        location_cam[:, 0], location_cam[:, 2]
    )
    return np.asarray(wrap_angle(angle)).reshape(-1)


def image_boxes(
    boxes_lidar: np.ndarray,
    calib: Calib,
    image_size: tuple[int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """2D boxes in image_02 of LiDAR-frame boxes (see the module doc for clipping).

    Args:
        boxes_lidar: ``(N, 7)`` LiDAR-frame boxes.
        calib: the sequence's calib.
        image_size: ``(width, height)``; default ``calib.image_size``.

    Returns:
        ``(bbox (N, 4) x1, y1, x2, y2 in pixels, visible (N,) bool)``; boxes
        not visible are ``[0, 0, 0, 0]``.
    """
    boxes = as_boxes(boxes_lidar, "boxes_lidar")
    width, height = calib.image_size if image_size is None else image_size
    bbox = np.zeros((len(boxes), 4))
    if len(boxes) == 0:
        return bbox, np.zeros(0, dtype=bool)
    corners = box_corners(boxes)  # (N, 8, 3)
    projection = calib.lidar_to_image
    homogeneous = np.concatenate([corners, np.ones(corners.shape[:2] + (1,))], axis=-1)
    uvw = homogeneous @ projection.T  # (N, 8, 3), linear in the LiDAR point
    depth = uvw[..., 2]
    # Edge cuts at depth NEAR_DEPTH (interpolating uvw is exact: it is linear).
    start, end = uvw[:, _EDGES[:, 0]], uvw[:, _EDGES[:, 1]]
    d0, d1 = start[..., 2], end[..., 2]
    crosses = (d0 - NEAR_DEPTH) * (d1 - NEAR_DEPTH) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (NEAR_DEPTH - d0) / (d1 - d0), 0.0)
    cuts = start + t[..., None] * (end - start)
    candidates = np.concatenate([uvw, cuts], axis=1)  # (N, 20, 3)
    valid = np.concatenate([depth >= NEAR_DEPTH, crosses], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = candidates[..., :2] / candidates[..., 2:3]
    u, v = uv[..., 0], uv[..., 1]
    raw = np.stack(
        [
            np.where(valid, u, np.inf).min(axis=1),
            np.where(valid, v, np.inf).min(axis=1),
            np.where(valid, u, -np.inf).max(axis=1),
            np.where(valid, v, -np.inf).max(axis=1),
        ],
        axis=1,
    )
    any_front = valid.any(axis=1)
    visible = (
        any_front
        & (raw[:, 2] >= 0)
        & (raw[:, 0] <= width - 1)
        & (raw[:, 3] >= 0)
        & (raw[:, 1] <= height - 1)
    )
    clipped = raw.copy()
    clipped[:, [0, 2]] = np.clip(raw[:, [0, 2]], 0, width - 1)
    clipped[:, [1, 3]] = np.clip(raw[:, [1, 3]], 0, height - 1)
    visible &= (clipped[:, 2] > clipped[:, 0]) & (clipped[:, 3] > clipped[:, 1])
    bbox[visible] = clipped[visible]
    return bbox, visible
