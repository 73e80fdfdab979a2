"""Ego motion from tracking labels alone: the static world's boxes move by the ego's motion.

KITTI's streets are lined with parked cars, so between two frames the largest set of
labelled objects whose boxes move rigidly together is (almost always) the static world,
and the motion that carries that set from frame ``f`` to frame ``f-1`` is the ego's
motion ``M_f = P_{f-1}^-1 P_f`` (``P`` world-from-LiDAR). Per consecutive pair of frames:

1. **Hypotheses** (RANSAC-style, exhaustive since a frame holds tens of objects): every
   pair of objects seen in both frames (two centres fix a planar rigid motion) and every
   single object (its centre and heading).
2. **Consensus**: the hypothesis with the most objects whose centre it carries within
   ``inlier_m`` of the centre in the other frame; ties go to the hypothesis nearest the
   previous pair's motion (the ego does not jump), then to the smaller residual.
3. **Refit**: least squares (2-D Kabsch) over the inliers, then over the objects within
   three median residuals of that fit (at least ``REFINE_FLOOR_M``), until the set stops
   changing; ``z`` is the median height change of the set. Pitch and roll are not
   observable from boxes: kept 0.

A pair is *reliable* when its static set has at least ``min_static`` objects. The
planar increments are then smoothed: a reliable increment whose static set disagrees by
more than ``SMOOTH_ABOVE_M`` (label noise) is averaged with its reliable neighbours (a
symmetric window, which keeps constant accelerations exact), and an unreliable pair takes
the nearest reliable increment (constant velocity), flagged.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from flowmot.boxes import wrap_angle
from flowmot.errors import InputError
from flowmot.kitti.calib import Calib
from flowmot.kitti.tracking import TrackingRows

INLIER_M = 0.3  # [m] centre distance under which an object follows a hypothesis
MIN_STATIC = 3  # objects in the static set for a reliable pair
# [m] the refit keeps objects within 3 median residuals of the fit, but never cuts below
# this: slow movers (a pedestrian's 0.15 m a frame) leave, label noise stays
REFINE_FLOOR_M = 0.1
MIN_BASELINE = 1.0
# [m] a fit whose static set agrees within this (median residual) is kept as measured;
# noisier fits are averaged with their neighbours
SMOOTH_ABOVE_M = 0.03  # [m] smallest distance between the two centres of a pair hypothesis


@dataclass(frozen=True)
class EgoEstimate:
    """Ego poses estimated from labels.

    Attributes:
        poses_world_lidar: ``(F, 4, 4)`` world-from-LiDAR poses; the world is frame 0's
            LiDAR frame.
        reliable: ``(F,)`` True where the motion into the frame was fitted on at least
            ``min_static`` static objects (frame 0: True); False: constant velocity.
        n_static: ``(F,)`` objects in the static set of the pair (frame - 1, frame).
        residual: ``(F,)`` [m] median distance, after smoothing, between a static
            object's centre and where the estimated motion carries it (NaN: none).
    """

    poses_world_lidar: np.ndarray
    reliable: np.ndarray
    n_static: np.ndarray
    residual: np.ndarray


@dataclass(frozen=True)
class _PairFit:
    motion: np.ndarray  # (4,) tx, ty, yaw, tz: frame f coordinates -> frame f-1
    static: np.ndarray  # (K,) indices into the pair's common objects
    residual: float  # [m] median centre residual of the static set under ``motion``


def _apply(motion: np.ndarray, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(motion[2]), np.sin(motion[2])
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1] + motion[0],
                            s * xy[:, 0] + c * xy[:, 1] + motion[1]])


def _hypotheses(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar motions ``(H, 3)`` (tx, ty, yaw) carrying boxes ``b`` onto ``a``: one per
    object (centre and heading) and one per pair of objects at least MIN_BASELINE apart."""
    yaw = wrap_angle(a[:, 6] - b[:, 6])
    out = [np.column_stack([a[:, 0] - (np.cos(yaw) * b[:, 0] - np.sin(yaw) * b[:, 1]),
                            a[:, 1] - (np.sin(yaw) * b[:, 0] + np.cos(yaw) * b[:, 1]), yaw])]
    pairs = np.array(list(combinations(range(len(a)), 2)), np.int64).reshape(-1, 2)
    if len(pairs):
        da, db = a[pairs[:, 1], :2] - a[pairs[:, 0], :2], b[pairs[:, 1], :2] - b[pairs[:, 0], :2]
        ok = (np.linalg.norm(db, axis=1) >= MIN_BASELINE) & (np.linalg.norm(da, axis=1) > 0)
        pairs, da, db = pairs[ok], da[ok], db[ok]
        yaw = wrap_angle(np.arctan2(da[:, 1], da[:, 0]) - np.arctan2(db[:, 1], db[:, 0]))
        mid_a = (a[pairs[:, 0], :2] + a[pairs[:, 1], :2]) / 2
        mid_b = (b[pairs[:, 0], :2] + b[pairs[:, 1], :2]) / 2
        c, s = np.cos(yaw), np.sin(yaw)
        out.append(np.column_stack([mid_a[:, 0] - (c * mid_b[:, 0] - s * mid_b[:, 1]),
                                    mid_a[:, 1] - (s * mid_b[:, 0] + c * mid_b[:, 1]), yaw]))
    return np.concatenate(out)


def _kabsch_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares planar motion (tx, ty, yaw) carrying points ``b`` onto ``a``."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (b - cb).T @ (a - ca)
    yaw = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([ca[0] - (c * cb[0] - s * cb[1]), ca[1] - (s * cb[0] + c * cb[1]), yaw])


def _fit_pair(a: np.ndarray, b: np.ndarray, prior: np.ndarray | None,
              inlier_m: float) -> _PairFit | None:
    """The static set and motion of one frame pair (boxes of the same objects, frame f-1
    in ``a`` and frame f in ``b``); None when no object is seen in both."""
    if len(a) == 0:
        return None
    hyp = _hypotheses(a, b)
    dist = np.stack([np.linalg.norm(_apply(h, b[:, :2]) - a[:, :2], axis=1) for h in hyp])
    inl = dist <= inlier_m
    count = inl.sum(axis=1)
    best = count == count.max()
    if prior is not None:
        gap = np.linalg.norm(hyp[:, :2] - prior[:2], axis=1) + 10.0 * np.abs(
            wrap_angle(hyp[:, 2] - prior[2]))
        best &= gap <= gap[best].min() + 0.2  # near the ego's previous motion
    score = np.where(best, np.where(inl, dist, 0.0).sum(axis=1), np.inf)
    motion = hyp[int(np.argmin(score))]
    static = np.flatnonzero(inl[int(np.argmin(score))])
    for _ in range(3):
        if len(static) >= 2:
            motion = _kabsch_2d(a[static, :2], b[static, :2])
        r = np.linalg.norm(_apply(motion, b[:, :2]) - a[:, :2], axis=1)
        limit = min(inlier_m, max(REFINE_FLOOR_M, 3.0 * float(np.median(r[static]))))
        refit = np.flatnonzero(r <= limit)
        if len(refit) == 0 or np.array_equal(refit, static):
            break
        static = refit
    tz = float(np.median(a[static, 2] - b[static, 2]))
    r = np.linalg.norm(_apply(motion, b[static, :2]) - a[static, :2], axis=1)
    return _PairFit(np.array([*motion, tz]), static, float(np.median(r)))


def _smooth(increments: np.ndarray, reliable: np.ndarray, noisy: np.ndarray) -> np.ndarray:
    """Noisy reliable planar increments (tx, ty, yaw) averaged with their reliable
    neighbours (window 3, symmetric: both neighbours or neither); unreliable increments
    take the nearest reliable one. Height changes are not smoothed (a bumpy road's are
    real), nor are fits whose static objects agree closely (a swerve's are real)."""
    out = increments.copy()
    good = np.flatnonzero(reliable[1:]) + 1  # increment 0 (into frame 0) is no motion
    n = len(increments)
    for k in good:
        if noisy[k] and 1 < k < n - 1 and reliable[k - 1] and reliable[k + 1]:
            window = increments[k - 1:k + 2, :3].copy()
            window[:, 2] = increments[k, 2] + wrap_angle(window[:, 2] - increments[k, 2])
            out[k, :3] = window.mean(axis=0)
    for k in np.flatnonzero(~reliable):
        if len(good) == 0:
            out[k] = 0.0
            continue
        before, after = good[good < k], good[good > k]
        near = before[-1] if len(before) else after[0]
        out[k] = out[near]
    return out


def _matrix(motion: np.ndarray) -> np.ndarray:
    c, s = np.cos(motion[2]), np.sin(motion[2])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = [motion[0], motion[1], motion[3]]
    return m


def ego_from_boxes(track_ids: list[np.ndarray], boxes_lidar: list[np.ndarray], *,
                   inlier_m: float = INLIER_M, min_static: int = MIN_STATIC) -> EgoEstimate:
    """Ego poses from per-frame object boxes (LiDAR frame, see the module doc).

    Args:
        track_ids: per frame, ``(K_f,)`` ids of the labelled objects (unique per frame).
        boxes_lidar: per frame, ``(K_f, 7)`` their boxes ``[x, y, z, l, w, h, yaw]``.
        inlier_m: centre distance [m] under which an object follows a motion.
        min_static: objects in the static set for a pair to count as reliable.
    """
    n = len(boxes_lidar)
    if len(track_ids) != n:
        raise InputError(f"ego_from_boxes: {len(track_ids)} id arrays for {n} frames")
    increments = np.zeros((n, 4))
    reliable = np.zeros(n, bool)
    reliable[0] = True
    n_static = np.zeros(n, np.int64)
    noisy = np.zeros(n, bool)
    pairs: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n
    prior = None
    for f in range(1, n):
        ids_a, ids_b = np.asarray(track_ids[f - 1]), np.asarray(track_ids[f])
        common, ia, ib = np.intersect1d(ids_a, ids_b, return_indices=True)
        a = np.asarray(boxes_lidar[f - 1], np.float64).reshape(-1, 7)[ia]
        b = np.asarray(boxes_lidar[f], np.float64).reshape(-1, 7)[ib]
        fit = _fit_pair(a, b, prior, inlier_m) if len(common) else None
        if fit is None:
            continue
        increments[f], n_static[f] = fit.motion, len(fit.static)
        noisy[f] = fit.residual > SMOOTH_ABOVE_M
        reliable[f] = len(fit.static) >= min_static
        pairs[f] = (a[fit.static], b[fit.static])
        if reliable[f]:
            prior = fit.motion
    smoothed = _smooth(increments, reliable, noisy)
    poses = np.tile(np.eye(4), (n, 1, 1))
    residual = np.full(n, np.nan)
    for f in range(1, n):
        poses[f] = poses[f - 1] @ _matrix(smoothed[f])
        if pairs[f] is not None:
            a, b = pairs[f]
            residual[f] = float(np.median(np.linalg.norm(
                _apply(smoothed[f], b[:, :2]) - a[:, :2], axis=1)))
    return EgoEstimate(poses, reliable, n_static, residual)


def ego_from_labels(labels: TrackingRows, calib: Calib, n_frames: int | None = None, *,
                    inlier_m: float = INLIER_M, min_static: int = MIN_STATIC) -> EgoEstimate:
    """Ego poses of a KITTI tracking sequence from its labels (module doc).

    Args:
        labels: the sequence's ``label_02`` rows (DontCare rows are ignored).
        calib: its calib (labels are in the camera frame).
        n_frames: frames of the sequence (default: the last labelled frame + 1).
        inlier_m, min_static: see :func:`ego_from_boxes`.
    """
    rows = labels.without_dontcare()
    last = int(rows.frame.max()) + 1 if len(rows) else 1
    n = last if n_frames is None else int(n_frames)
    if n < last:
        raise InputError(f"ego_from_labels: labels reach frame {last - 1} but n_frames is {n}")
    boxes = rows.boxes_lidar(calib)
    ids, per_frame = [], []
    for f in range(n):
        at = rows.frame == f
        ids.append(rows.track_id[at])
        per_frame.append(boxes[at])
    return ego_from_boxes(ids, per_frame, inlier_m=inlier_m, min_static=min_static)
