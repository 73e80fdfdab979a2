"""3D boxes in the LiDAR frame: corners, yaw wrapping, rigid transforms, IoU.

A box is ``[x, y, z, l, w, h, yaw]``: (x, y, z) the box **centre** in the
LiDAR frame (x forward, y left, z up, metres), ``l`` along the heading, ``w``
across it, ``h`` vertical, ``yaw`` about +z (0 along +x, counter-clockwise
positive, wrapped to [-pi, pi)). Arrays of boxes are plain ``(N, 7)`` float
arrays.

The overlap functions return ``(N, M)`` matrices computed vectorised over all
pairs: the bird's-eye-view intersection of two convex quadrilaterals is the
convex polygon spanned by the corners of each inside the other and the
edge-edge crossings, whose area follows from sorting those points by angle
about their centroid (shoelace formula). Pairs whose bounding circles are
disjoint are skipped. Identical boxes give exactly 1.0 (AB3DMOT's original
code returns NaN there).
"""

from __future__ import annotations

import numpy as np

from flowmot.errors import InputError

BOX_DIM = 7

# Corner order of box_corners(): bottom face then top face, each
# counter-clockwise seen from above, starting at front-left:
# 0 front-left-bottom, 1 rear-left-bottom, 2 rear-right-bottom, 3 front-right-bottom,
# 4..7 the same on the top face.
_CORNER_SIGNS_XY = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * 0.5


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (radians) to [-pi, pi)."""
    wrapped = np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def as_boxes(boxes: np.ndarray, name: str = "boxes") -> np.ndarray:
    """Return ``boxes`` as a validated ``(N, 7)`` float64 array.

    Raises:
        InputError: wrong shape, non-finite values, or a non-positive size.
    """
    array = np.asarray(boxes, dtype=np.float64)
    if array.ndim == 1 and array.shape[0] == BOX_DIM:
        array = array[None, :]
    if array.size == 0:
        return np.zeros((0, BOX_DIM), dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != BOX_DIM:
        raise InputError(f"{name}: expected an (N, 7) array, got shape {array.shape}")
    bad_value = ~np.isfinite(array).all(axis=1)
    if bad_value.any():
        index = int(np.flatnonzero(bad_value)[0])
        raise InputError(f"{name}[{index}] has a non-finite value: {array[index].tolist()}")
    bad_size = (array[:, 3:6] <= 0).any(axis=1)
    if bad_size.any():
        index = int(np.flatnonzero(bad_size)[0])
        raise InputError(
            f"{name}[{index}] is degenerate (l, w, h must be > 0): {array[index].tolist()}"
        )
    return array


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """Bird's-eye-view corners ``(N, 4, 2)``, counter-clockwise from front-left."""
    boxes = as_boxes(boxes)
    local = _CORNER_SIGNS_XY[None, :, :] * boxes[:, None, 3:5]
    cos, sin = np.cos(boxes[:, 6])[:, None], np.sin(boxes[:, 6])[:, None]
    x = cos * local[..., 0] - sin * local[..., 1] + boxes[:, 0:1]
    y = sin * local[..., 0] + cos * local[..., 1] + boxes[:, 1:2]
    return np.stack([x, y], axis=-1)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """3D corners ``(N, 8, 3)``: bottom face (0-3) then top face (4-7), see module doc."""
    boxes = as_boxes(boxes)
    xy = bev_corners(boxes)
    z_bottom = (boxes[:, 2] - boxes[:, 5] / 2)[:, None, None]
    z_top = (boxes[:, 2] + boxes[:, 5] / 2)[:, None, None]
    bottom = np.concatenate([xy, np.broadcast_to(z_bottom, xy.shape[:2] + (1,))], axis=-1)
    top = np.concatenate([xy, np.broadcast_to(z_top, xy.shape[:2] + (1,))], axis=-1)
    return np.concatenate([bottom, top], axis=1)


def transform_boxes(boxes: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Apply a rigid 4x4 ``transform`` (new-frame-from-old-frame) to boxes.

    The centre is transformed as a point and the yaw gains the rotation's
    heading change about +z. Rotations that tilt the z axis are not
    representable by ``[x, y, z, l, w, h, yaw]`` boxes; only their yaw part is kept.
    """
    boxes = as_boxes(boxes)
    transform = np.asarray(transform, dtype=np.float64)
    if transform.shape != (4, 4):
        raise InputError(f"transform: expected a 4x4 matrix, got shape {transform.shape}")
    out = boxes.copy()
    out[:, 0:3] = boxes[:, 0:3] @ transform[:3, :3].T + transform[:3, 3]
    heading = np.stack([np.cos(boxes[:, 6]), np.sin(boxes[:, 6]), np.zeros(len(boxes))], axis=1)
    heading = heading @ transform[:3, :3].T
    out[:, 6] = wrap_angle(np.arctan2(heading[:, 1], heading[:, 0]))
    return out


def box_volume(boxes: np.ndarray) -> np.ndarray:
    """Volumes ``(N,)`` in cubic metres."""
    boxes = as_boxes(boxes)
    return boxes[:, 3] * boxes[:, 4] * boxes[:, 5]


def points_in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Index of the box containing each point, -1 for none: ``(P,)`` int64.

    Points on a face count as inside. Where boxes overlap, the lowest box
    index wins. Points must be ``(P, 3)`` (extra columns are ignored).
    """
    boxes = as_boxes(boxes)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise InputError(f"points: expected a (P, 3) array, got shape {points.shape}")
    result = np.full(len(points), -1, dtype=np.int64)
    if len(points) == 0 or len(boxes) == 0:
        return result
    cos, sin = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    half = boxes[:, 3:6] / 2
    chunk = max(1, 2_000_000 // len(boxes))
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk, :3]
        d = p[:, None, :] - boxes[None, :, 0:3]
        local_x = cos * d[..., 0] + sin * d[..., 1]
        local_y = -sin * d[..., 0] + cos * d[..., 1]
        inside = (
            (np.abs(local_x) <= half[:, 0])
            & (np.abs(local_y) <= half[:, 1])
            & (np.abs(d[..., 2]) <= half[:, 2])
        )
        hit = inside.any(axis=1)
        result[start : start + chunk][hit] = np.argmax(inside[hit], axis=1)
    return result
