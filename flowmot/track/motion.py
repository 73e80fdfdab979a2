"""FlowMOT instance prediction: per-tracklet offsets from scene flow (paper §III-C).

The translation of a tracklet between frames t-1 and t is the mean scene flow
of the previous frame's points inside its box (paper Eq. 2). Scene flow here
follows DESIGN.md: ``p + f`` is the point in frame t's LiDAR frame, so ego
motion is included and ``box_{t-1} + mean flow`` lands in frame t's
coordinates. The heading change comes from a constant angular-velocity model
over the tracklet's observed headings.
"""

from __future__ import annotations

import numpy as np

HALF_PI = np.pi / 2


def points_in_each_box(points_lidar: np.ndarray, boxes_lidar: np.ndarray) -> list[np.ndarray]:
    """Indices of the points inside each box, every box on its own.

    Unlike :func:`flowmot.boxes.points_in_boxes` (one box per point, lowest
    index wins), a point inside two overlapping boxes is listed for both: two
    tracklets on one object should both see its flow. Points on a face count
    as inside, as there. The points are sorted by x once and each box only
    tests the points in its bounding x-slab, so the cost is about
    ``O(P log P + sum of slab sizes)`` instead of ``O(P * T)``.

    Args:
        points_lidar: ``(P, >=3)`` points, LiDAR frame.
        boxes_lidar: ``(T, 7)`` boxes, same frame (finite, positive sizes).

    Returns:
        ``T`` int64 index arrays into ``points_lidar``, each ascending.
    """
    boxes = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    points = np.asarray(points_lidar, dtype=np.float64)
    if len(boxes) == 0:
        return []
    empty = np.zeros(0, dtype=np.int64)
    if len(points) == 0:
        return [empty] * len(boxes)
    xyz = points[:, :3]
    order = np.argsort(xyz[:, 0], kind="stable")
    sorted_x = xyz[order, 0]
    radius = 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    low = np.searchsorted(sorted_x, boxes[:, 0] - radius, side="left")
    high = np.searchsorted(sorted_x, boxes[:, 0] + radius, side="right")
    cos, sin = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    half = boxes[:, 3:6] / 2
    result = []
    for i in range(len(boxes)):
        if high[i] <= low[i]:
            result.append(empty)
            continue
        cand = order[low[i] : high[i]]
        d = xyz[cand] - boxes[i, 0:3]
        local_x = cos[i] * d[:, 0] + sin[i] * d[:, 1]
        local_y = -sin[i] * d[:, 0] + cos[i] * d[:, 1]
        inside = (
            (np.abs(local_x) <= half[i, 0])
            & (np.abs(local_y) <= half[i, 1])
            & (np.abs(d[:, 2]) <= half[i, 2])
        )
        result.append(np.sort(cand[inside]))
    return result


def mean_flow_in_boxes(
    points_prev_lidar: np.ndarray, flow: np.ndarray, boxes_prev_lidar: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean scene flow of the previous frame's points inside each box (paper Eq. 2).

    Points whose coordinates or flow are not finite are ignored.

    Args:
        points_prev_lidar: ``(P, >=3)`` points of frame t-1, LiDAR frame t-1.
        flow: ``(P, 3)`` their scene flow into frame t (DESIGN.md convention).
        boxes_prev_lidar: ``(T, 7)`` tracklet boxes of frame t-1.

    Returns:
        ``(T, 3)`` mean flow (zeros where a box holds no point) and ``(T,)``
        the number of points averaged.
    """
    points = np.asarray(points_prev_lidar, dtype=np.float64)
    flow = np.asarray(flow, dtype=np.float64)
    n_boxes = len(np.asarray(boxes_prev_lidar).reshape(-1, 7))
    offsets = np.zeros((n_boxes, 3))
    counts = np.zeros(n_boxes, dtype=np.int64)
    if len(points) == 0 or n_boxes == 0:
        return offsets, counts
    finite = np.isfinite(points[:, :3]).all(axis=1) & np.isfinite(flow).all(axis=1)
    keep = np.flatnonzero(finite)
    points, flow = points[keep], flow[keep]
    for i, inside in enumerate(points_in_each_box(points, boxes_prev_lidar)):
        counts[i] = len(inside)
        if len(inside):
            offsets[i] = flow[inside].mean(axis=0)
    return offsets, counts


def half_turn_difference(to_angle: np.ndarray | float, from_angle: np.ndarray | float):
    """``to - from`` wrapped to [-pi/2, pi/2): the heading change, blind to a pi flip.

    Detectors often report a heading flipped by pi between frames; a flip is
    not a turn.
    """
    diff = np.asarray(to_angle, dtype=np.float64) - np.asarray(from_angle, dtype=np.float64)
    wrapped = np.mod(diff + HALF_PI, np.pi) - HALF_PI
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def yaw_rate(frames: np.ndarray, yaws: np.ndarray) -> float:
    """Constant angular velocity (radians per frame step) from observed headings.

    The rate is the total heading change over the observations divided by the
    number of frame steps they span, each consecutive change taken modulo pi
    (see :func:`half_turn_difference`). With fewer than two observations the
    rate is 0.

    Args:
        frames: ``(K,)`` increasing frame counters of the observations.
        yaws: ``(K,)`` observed headings (radians).
    """
    frames = np.asarray(frames, dtype=np.float64)
    yaws = np.asarray(yaws, dtype=np.float64)
    if len(frames) < 2 or frames[-1] <= frames[0]:
        return 0.0
    total = float(np.sum(half_turn_difference(yaws[1:], yaws[:-1])))
    return total / float(frames[-1] - frames[0])
