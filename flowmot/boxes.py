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


def rotation_z(angle: float) -> np.ndarray:
    """3x3 rotation about the z axis by ``angle`` radians (counter-clockwise seen from above)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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


_CELL = 1.0  # [m] smallest cell of the search grid
_GRID_CELLS = 128  # at most this many cells along an axis (coarser cells beyond)


def box_point_pairs(
    points_lidar: np.ndarray, boxes_lidar: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every (box, point) pair with the point inside the box, each box on its own.

    Unlike :func:`points_in_boxes` (one box per point, lowest index wins,
    built on this), a point inside two overlapping boxes pairs with both: two
    tracklets on one object should both see its flow. Points on a face count
    as inside, as there; NaN points are inside nothing.

    Testing all ``P x T`` pairs costs ~3 ms a frame for 20k points and 30
    boxes (~30 ms for the RL env's 10k points x 33 grown boxes). Here each box's bounding square is
    rasterised into a coarse bird's-eye grid over the boxes' extent (cells
    of 1 m, coarser if the boxes spread over more than 128 m); each
    point looks up its cell and is tested only against the boxes listed
    there, all in one vectorised pass: cost ``O(P + candidate pairs)``.

    Args:
        points_lidar: ``(P, >=3)`` points, LiDAR frame.
        boxes_lidar: ``(T, 7)`` boxes, same frame (finite, positive sizes).

    Returns:
        ``(K,)`` box indices and ``(K,)`` point indices (int64), in no set order.
    """
    boxes = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    points = np.asarray(points_lidar, dtype=np.float64)
    none = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if len(boxes) == 0 or len(points) == 0:
        return none
    radius = 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    low = boxes[:, 0:2] - radius[:, None]
    high = boxes[:, 0:2] + radius[:, None]
    origin = low.min(axis=0)
    extent = high.max(axis=0) - origin
    cell = max(_CELL, float(extent.max()) / (_GRID_CELLS - 1))
    shape = (extent / cell).astype(np.int64) + 1  # cells along x, y
    first = ((low - origin) / cell).astype(np.int64)
    last = np.minimum(((high - origin) / cell).astype(np.int64), shape - 1)
    # (cell, box) pairs of every cell a box's square touches, grouped by cell
    span = last - first + 1
    per_box = span[:, 0] * span[:, 1]
    pair_box = np.repeat(np.arange(len(boxes)), per_box)
    k = np.arange(len(pair_box)) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    pair_cell = ((first[pair_box, 0] + k // span[pair_box, 1]) * shape[1]
                 + first[pair_box, 1] + k % span[pair_box, 1])
    by_cell = np.argsort(pair_cell, kind="stable")
    pair_box = pair_box[by_cell]
    counts = np.bincount(pair_cell, minlength=int(shape[0] * shape[1]))
    starts = np.cumsum(counts) - counts

    # cell of every point; truncation maps points up to one cell below the grid onto its
    # first cell (the exact test rejects them), NaN/inf cast to a negative int: off the grid
    inv = 1.0 / cell
    with np.errstate(invalid="ignore"):
        ix = ((points[:, 0] - origin[0]) * inv).astype(np.intp)
        iy = ((points[:, 1] - origin[1]) * inv).astype(np.intp)
    on_grid = (ix.view(np.uintp) < shape[0]) & (iy.view(np.uintp) < shape[1])
    point_ids = np.flatnonzero(on_grid)
    point_cell = ix[point_ids] * shape[1] + iy[point_ids]
    n_cand = counts[point_cell]
    hit = n_cand > 0
    point_ids, point_cell, n_cand = point_ids[hit], point_cell[hit], n_cand[hit]
    total = int(n_cand.sum())
    if total == 0:
        return none
    offsets = np.arange(total) - np.repeat(np.cumsum(n_cand) - n_cand, n_cand)
    cand = np.repeat(point_ids, n_cand)
    cand_box = pair_box[np.repeat(starts[point_cell], n_cand) + offsets]

    # two gathers (candidate points, per-box parameters), then column arithmetic
    params = np.column_stack([boxes[:, 0:3], np.cos(boxes[:, 6]), np.sin(boxes[:, 6]),
                              boxes[:, 3:6] / 2])[cand_box]
    d = points[cand, 0:3] - params[:, 0:3]
    cos, sin = params[:, 3], params[:, 4]
    inside = np.abs(cos * d[:, 0] + sin * d[:, 1]) <= params[:, 5]
    inside &= np.abs(cos * d[:, 1] - sin * d[:, 0]) <= params[:, 6]
    inside &= np.abs(d[:, 2]) <= params[:, 7]
    return cand_box[inside], cand[inside]


def points_in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Index of the box containing each point, -1 for none: ``(P,)`` int64.

    Points on a face count as inside. Where boxes overlap, the lowest box
    index wins. Points must be ``(P, 3)`` (extra columns are ignored). Only
    nearby (point, box) pairs are tested (:func:`box_point_pairs`).
    """
    boxes = as_boxes(boxes)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise InputError(f"points: expected a (P, 3) array, got shape {points.shape}")
    owner = np.full(len(points), len(boxes), dtype=np.int64)
    box_index, point_index = box_point_pairs(points, boxes)
    np.minimum.at(owner, point_index, box_index)
    owner[owner == len(boxes)] = -1
    return owner


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _convex_area_from_points(points: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Area of the convex polygon whose vertices are the valid ``points``.

    ``points`` is ``(K, P, 2)``, ``valid`` ``(K, P)``; every valid point must lie
    on the boundary of its polygon (true for clipped convex polygons), so
    sorting by angle about the centroid gives the boundary order.
    """
    count = valid.sum(axis=1)
    weights = valid.astype(np.float64)
    centroid = (points * weights[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    rel = points - centroid[:, None, :]
    angle = np.where(valid, np.arctan2(rel[..., 1], rel[..., 0]), np.inf)
    order = np.argsort(angle, axis=1)
    rel = np.take_along_axis(rel, order[..., None], axis=1)
    sorted_valid = np.take_along_axis(valid, order, axis=1)
    # Invalid points (sorted last) collapse onto the last valid one: zero-area segments.
    last = np.maximum(count - 1, 0)
    last_point = rel[np.arange(len(rel)), last]
    rel = np.where(sorted_valid[..., None], rel, last_point[:, None, :])
    area = 0.5 * _cross2(rel, np.roll(rel, -1, axis=1)).sum(axis=1)
    return np.where(count >= 3, np.abs(area), 0.0)


def _inside_convex(points: np.ndarray, polygon: np.ndarray, tolerance: np.ndarray) -> np.ndarray:
    """Whether ``points (K, P, 2)`` lie in counter-clockwise ``polygon (K, 4, 2)``."""
    edges = np.roll(polygon, -1, axis=1) - polygon  # (K, 4, 2)
    rel = points[:, :, None, :] - polygon[:, None, :, :]  # (K, P, 4, 2)
    cross = _cross2(edges[:, None, :, :], rel)  # (K, P, 4)
    return (cross >= -tolerance[:, None, None]).all(axis=2)


def _intersection_area_pairs(quad_a: np.ndarray, quad_b: np.ndarray) -> np.ndarray:
    """BEV intersection area of paired counter-clockwise quadrilaterals ``(K, 4, 2)``.

    Each pair is moved to the centre of its first quadrilateral first: the tolerances scale
    with the coordinates' size, which is then the boxes' own, wherever the pair lies (20 m
    from the sensor, a 1e-6 rad turn would otherwise fall within them)."""
    origin = quad_a.mean(axis=1, keepdims=True)
    quad_a, quad_b = quad_a - origin, quad_b - origin
    scale = np.maximum(np.abs(quad_a).max(axis=(1, 2)), np.abs(quad_b).max(axis=(1, 2)))
    tolerance = 1e-9 * np.maximum(scale, 1.0) ** 2
    a_in_b = _inside_convex(quad_a, quad_b, tolerance)
    b_in_a = _inside_convex(quad_b, quad_a, tolerance)
    # Edge-edge crossings: segment p + t r of A against q + u s of B.
    p = quad_a[:, :, None, :]
    r = (np.roll(quad_a, -1, axis=1) - quad_a)[:, :, None, :]
    q = quad_b[:, None, :, :]
    s = (np.roll(quad_b, -1, axis=1) - quad_b)[:, None, :, :]
    denom = _cross2(r, s)  # (K, 4, 4)
    qp = q - p
    parallel = np.abs(denom) <= tolerance[:, None, None]
    safe = np.where(parallel, 1.0, denom)
    t = _cross2(qp, s) / safe
    u = _cross2(qp, r) / safe
    eps = 1e-12
    crossing = ~parallel & (t >= -eps) & (t <= 1 + eps) & (u >= -eps) & (u <= 1 + eps)
    crossing_points = (p + t[..., None] * r).reshape(len(quad_a), 16, 2)
    points = np.concatenate([quad_a, quad_b, crossing_points], axis=1)
    valid = np.concatenate([a_in_b, b_in_a, crossing.reshape(len(quad_a), 16)], axis=1)
    return _convex_area_from_points(points, valid)


def _pairwise_intersection(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV intersection areas ``(N, M)``, computed only for pairs whose circles meet."""
    area = np.zeros((len(a), len(b)), dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        return area
    radius_a = 0.5 * np.hypot(a[:, 3], a[:, 4])
    radius_b = 0.5 * np.hypot(b[:, 3], b[:, 4])
    centre_distance = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    rows, cols = np.nonzero(centre_distance < radius_a[:, None] + radius_b[None, :])
    if len(rows) == 0:
        return area
    quads_a, quads_b = bev_corners(a), bev_corners(b)
    chunk = 200_000
    for start in range(0, len(rows), chunk):
        r, c = rows[start : start + chunk], cols[start : start + chunk]
        area[r, c] = _intersection_area_pairs(quads_a[r], quads_b[c])
    return area


def _identical(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    same = (a[:, None, :6] == b[None, :, :6]).all(axis=2)
    yaw_diff = np.abs(wrap_angle(a[:, None, 6] - b[None, :, 6]))
    return same & (yaw_diff == 0)


def _height_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    top = np.minimum(a[:, None, 2] + a[:, None, 5] / 2, b[None, :, 2] + b[None, :, 5] / 2)
    bottom = np.maximum(a[:, None, 2] - a[:, None, 5] / 2, b[None, :, 2] - b[None, :, 5] / 2)
    return np.maximum(top - bottom, 0.0)


def _overlap_ratio(inter: np.ndarray, union: np.ndarray, a: np.ndarray, b: np.ndarray):
    """IoU from intersection and union, clipped to [0, 1]; exactly 1.0 for identical boxes."""
    iou = np.clip(inter / union, 0.0, 1.0)
    return np.where(_identical(a, b), 1.0, iou)


def _volume_overlap(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3D intersection and union volumes ``(N, M)`` of validated boxes."""
    inter = _pairwise_intersection(a, b) * _height_overlap(a, b)
    return inter, box_volume(a)[:, None] + box_volume(b)[None, :] - inter


def bev_iou(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Bird's-eye-view (rotated rectangle) IoU matrix ``(N, M)`` in [0, 1]."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    inter = _pairwise_intersection(a, b)
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    return _overlap_ratio(inter, area_a[:, None] + area_b[None, :] - inter, a, b)


def iou3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """3D IoU matrix ``(N, M)``: BEV intersection x height overlap over the union volume."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    inter, union = _volume_overlap(a, b)
    return _overlap_ratio(inter, union, a, b)


def iou3d_pairs(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """3D IoU of row-paired boxes ``(K,)``: ``iou3d(a, b)`` diagonal without the matrix."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    if len(a) != len(b):
        raise InputError(f"iou3d_pairs: {len(a)} and {len(b)} boxes")
    inter = np.zeros(len(a))
    reach = 0.5 * (np.hypot(a[:, 3], a[:, 4]) + np.hypot(b[:, 3], b[:, 4]))
    near = np.flatnonzero(np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1]) < reach)
    if len(near):
        inter[near] = _intersection_area_pairs(bev_corners(a[near]), bev_corners(b[near]))
    top = np.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
    bottom = np.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    inter = inter * np.maximum(top - bottom, 0.0)
    union = box_volume(a) + box_volume(b) - inter
    iou = np.clip(inter / union, 0.0, 1.0)
    same = (a[:, :6] == b[:, :6]).all(axis=1) & (wrap_angle(a[:, 6] - b[:, 6]) == 0)
    return np.where(same, 1.0, iou)


def _hull_area_of_pairs(points: np.ndarray) -> np.ndarray:
    """Convex-hull area of each small point set ``(K, P, 2)``: Andrew's monotone chain,
    vectorised over K.

    The points are sorted by x, then y (exact, no arithmetic); the lower chain keeps each
    point while the last two make a left turn to it, and so does the upper chain over the
    points in reverse; the shoelace sum over both chains is the hull area. Unlike a gift
    wrap from a start point, the chains cannot pass over their ends when points lie
    within rounding of an edge (such turns only decide slivers of rounding size).
    """
    k, n, _ = points.shape
    centre = points.mean(axis=1, keepdims=True)
    scale = np.maximum(np.abs(points - centre).max(axis=(1, 2)), 1e-300)
    unit = (points - centre) / scale[:, None, None]
    order = np.lexsort((unit[..., 1], unit[..., 0]), axis=-1)
    ordered = np.take_along_axis(unit, order[..., None], axis=1)
    rows = np.arange(k)
    twice_area = np.zeros(k)
    for chain in (ordered, ordered[:, ::-1]):
        stack = np.zeros((k, n, 2))
        size = np.zeros(k, dtype=np.int64)
        for i in range(n):
            p = chain[:, i]
            for _ in range(i):  # pop while the last two do not turn left to p
                last = stack[rows, np.maximum(size - 1, 0)]
                before = stack[rows, np.maximum(size - 2, 0)]
                pop = (size >= 2) & (_cross2(last - before, p - before) <= 0.0)
                if not pop.any():
                    break
                size -= pop
            stack[rows, size] = p
            size += 1
        edge = _cross2(stack[:, :-1], stack[:, 1:])  # (K, n - 1)
        twice_area += np.where(np.arange(n - 1)[None] < (size - 1)[:, None], edge, 0.0).sum(1)
    return 0.5 * np.abs(twice_area) * scale**2


def giou3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Generalised 3D IoU matrix ``(N, M)`` in [-1, 1].

    GIoU = IoU - (C - U) / C with C the convex-hull area of both BEV rectangles
    times the union of the vertical extents (AB3DMOT's definition).
    """
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        return np.zeros((n, m), dtype=np.float64)
    inter, union = _volume_overlap(a, b)
    iou = _overlap_ratio(inter, union, a, b)
    quads_a, quads_b = bev_corners(a), bev_corners(b)
    rows, cols = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    hull = np.empty(n * m, dtype=np.float64)
    chunk = 20_000
    for start in range(0, n * m, chunk):
        r, c = rows[start : start + chunk], cols[start : start + chunk]
        hull[start : start + chunk] = _hull_area_of_pairs(
            np.concatenate([quads_a[r], quads_b[c]], axis=1)
        )
    top = np.maximum(a[:, None, 2] + a[:, None, 5] / 2, b[None, :, 2] + b[None, :, 5] / 2)
    bottom = np.minimum(a[:, None, 2] - a[:, None, 5] / 2, b[None, :, 2] - b[None, :, 5] / 2)
    enclosing = hull.reshape(n, m) * (top - bottom)
    enclosing = np.maximum(enclosing, union)
    giou = iou - (enclosing - union) / enclosing
    giou = np.where(_identical(a, b), 1.0, giou)
    return np.clip(giou, -1.0, 1.0)
