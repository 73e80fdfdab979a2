"""FlowMOT instance prediction: per-tracklet offsets from scene flow (paper §III-C).

The translation of a tracklet between frames t-1 and t is the mean scene flow
of the previous frame's points inside its box (paper Eq. 2). Scene flow here
follows docs/architecture.md: ``p + f`` is the point in frame t's LiDAR frame, so ego
motion is included and ``box_{t-1} + mean flow`` lands in frame t's
coordinates. The heading change comes from a constant angular-velocity model
over the tracklet's observed headings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

HALF_PI = np.pi / 2


_CELL = 1.0  # [m] smallest cell of the search grid
_GRID_CELLS = 128  # at most this many cells along an axis (coarser cells beyond)


def box_point_pairs(
    points_lidar: np.ndarray, boxes_lidar: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every (box, point) pair with the point inside the box, each box on its own.

    Unlike :func:`flowmot.boxes.points_in_boxes` (one box per point, lowest
    index wins), a point inside two overlapping boxes pairs with both: two
    tracklets on one object should both see its flow. Points on a face count
    as inside, as there; NaN points are inside nothing.

    Why not ``points_in_boxes``: it tests all ``P x T`` pairs, ~3 ms a frame
    for 20k points and 30 boxes. Here each box's bounding square is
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


def points_in_each_box(points_lidar: np.ndarray, boxes_lidar: np.ndarray) -> list[np.ndarray]:
    """Indices of the points inside each box (see :func:`box_point_pairs`), each ascending."""
    n_boxes = len(np.asarray(boxes_lidar).reshape(-1, 7))
    box_index, point_index = box_point_pairs(points_lidar, boxes_lidar)
    sort = np.lexsort((point_index, box_index))
    box_index, point_index = box_index[sort], point_index[sort]
    bounds = np.searchsorted(box_index, np.arange(n_boxes + 1))
    return [point_index[bounds[i] : bounds[i + 1]] for i in range(n_boxes)]


def _sum_by_box(box_index: np.ndarray, rows: np.ndarray, n_boxes: int):
    """Per-box sums ``(T, 3)`` of ``rows`` and counts ``(T,)`` (bincounts on contiguous axes)."""
    counts = np.bincount(box_index, minlength=n_boxes)
    by_axis = np.ascontiguousarray(rows.T, dtype=np.float64)
    sums = np.stack([np.bincount(box_index, weights=by_axis[k], minlength=n_boxes)
                     for k in range(3)], axis=1)
    return sums.reshape(n_boxes, 3), counts


def mean_flow_in_boxes(
    points_prev_lidar: np.ndarray, flow: np.ndarray, boxes_prev_lidar: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean scene flow of the previous frame's points inside each box (paper Eq. 2).

    Points whose coordinates or flow are not finite are ignored.

    Args:
        points_prev_lidar: ``(P, >=3)`` points of frame t-1, LiDAR frame t-1.
        flow: ``(P, 3)`` their scene flow into frame t (docs/architecture.md convention).
        boxes_prev_lidar: ``(T, 7)`` tracklet boxes of frame t-1.

    Returns:
        ``(T, 3)`` mean flow (zeros where a box holds no point) and ``(T,)``
        the number of points averaged.
    """
    n_boxes = len(np.asarray(boxes_prev_lidar).reshape(-1, 7))
    box_index, point_index = box_point_pairs(points_prev_lidar, boxes_prev_lidar)
    rows = np.asarray(flow)[point_index]
    sums, counts = _sum_by_box(box_index, rows, n_boxes)
    if not np.isfinite(sums).all():  # rare: drop the points whose flow is NaN/inf, sum again
        good = np.isfinite(rows.sum(axis=1))
        sums, counts = _sum_by_box(box_index[good], rows[good], n_boxes)
    offsets = sums / np.maximum(counts, 1)[:, None]
    return offsets, counts.astype(np.int64)


def half_turn_difference(to_angle: np.ndarray | float, from_angle: np.ndarray | float):
    """``to - from`` wrapped to [-pi/2, pi/2): the heading change, blind to a pi flip.

    Detectors often report a heading flipped by pi between frames; a flip is
    not a turn.
    """
    diff = np.asarray(to_angle, dtype=np.float64) - np.asarray(from_angle, dtype=np.float64)
    wrapped = np.mod(diff + HALF_PI, np.pi) - HALF_PI
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def yaw_rate(frames: Sequence[int], yaws: Sequence[float]) -> float:
    """Constant angular velocity (radians per frame step) from observed headings.

    The rate is the total heading change over the observations divided by the
    number of frame steps they span, each consecutive change taken modulo pi
    (see :func:`half_turn_difference`). With fewer than two observations the
    rate is 0. Plain floats: it runs once per match on a handful of values.

    Args:
        frames: ``K`` increasing frame counters of the observations.
        yaws: ``K`` observed headings (radians).
    """
    if len(frames) < 2 or frames[-1] <= frames[0]:
        return 0.0
    total = 0.0
    for before, after in zip(yaws[:-1], yaws[1:], strict=True):
        total += (after - before + HALF_PI) % math.pi - HALF_PI
    return total / float(frames[-1] - frames[0])
