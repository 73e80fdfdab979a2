"""Data association shared by FlowMOT and AB3DMOT: 3D IoU + Hungarian matching.

Both trackers (FlowMOT paper §III-C, AB3DMOT 2020) build the 3D IoU matrix
between predicted tracklet boxes and the frame's detections, solve the
assignment maximising total IoU with :func:`scipy.optimize.linear_sum_assignment`,
and reject assigned pairs whose IoU is below ``iou_min`` (0.01 in both papers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowmot.boxes import iou3d


@dataclass(frozen=True)
class Assignment:
    """The result of one association step.

    Attributes:
        matches: ``(K, 2)`` int64 rows ``(track index, detection index)``.
        unmatched_tracks: ``(T - K,)`` track indices, ascending.
        unmatched_detections: ``(M - K,)`` detection indices, ascending.
        iou: ``(T, M)`` the 3D IoU matrix used.
    """

    matches: np.ndarray
    unmatched_tracks: np.ndarray
    unmatched_detections: np.ndarray
    iou: np.ndarray


def assign(iou: np.ndarray, iou_min: float) -> Assignment:
    """Hungarian assignment on a given ``(T, M)`` similarity matrix.

    Pairs the optimal assignment makes with ``iou < iou_min`` are dropped and
    both sides count as unmatched (AB3DMOT's rule).
    """
    iou = np.asarray(iou, dtype=np.float64)
    n_tracks, n_dets = iou.shape
    if n_tracks and n_dets:
        from scipy.optimize import linear_sum_assignment  # lazy: keeps `--help` fast

        rows, cols = linear_sum_assignment(iou, maximize=True)
        keep = iou[rows, cols] >= iou_min
        matches = np.stack([rows[keep], cols[keep]], axis=1).astype(np.int64)
    else:
        matches = np.zeros((0, 2), dtype=np.int64)
    unmatched_tracks = np.setdiff1d(np.arange(n_tracks), matches[:, 0])
    unmatched_dets = np.setdiff1d(np.arange(n_dets), matches[:, 1])
    return Assignment(matches, unmatched_tracks, unmatched_dets, iou)


def associate(
    predicted_lidar: np.ndarray, detections_lidar: np.ndarray, iou_min: float = 0.01
) -> Assignment:
    """Match predicted tracklet boxes to detection boxes by 3D IoU.

    Args:
        predicted_lidar: ``(T, 7)`` predicted tracklet boxes, current LiDAR frame.
        detections_lidar: ``(M, 7)`` detection boxes, current LiDAR frame.
        iou_min: smallest 3D IoU accepted for a match.
    """
    predicted = np.asarray(predicted_lidar, dtype=np.float64).reshape(-1, 7)
    detections = np.asarray(detections_lidar, dtype=np.float64).reshape(-1, 7)
    if len(predicted) and len(detections):
        iou = iou3d(predicted, detections)
    else:
        iou = np.zeros((len(predicted), len(detections)))
    return assign(iou, iou_min)
