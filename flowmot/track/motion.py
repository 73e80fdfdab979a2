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

from flowmot.boxes import box_point_pairs

HALF_PI = np.pi / 2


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
    flow = np.asarray(flow)
    known = np.isfinite(flow).all(axis=1)
    if known.all():
        box_index, point_index = box_point_pairs(points_prev_lidar, boxes_prev_lidar)
    else:  # a query's flow (NaN away from the boxes): only its rows are tested, in order,
        keep = np.flatnonzero(known)  # so each box sums the same points in the same order
        box_index, point_index = box_point_pairs(np.asarray(points_prev_lidar)[keep],
                                                 boxes_prev_lidar)
        point_index = keep[point_index]
    rows = flow[point_index]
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
