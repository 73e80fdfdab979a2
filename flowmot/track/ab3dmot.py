"""The AB3DMOT baseline (Weng et al., IROS 2020 version), re-implemented from the facts.

Facts from ``reference/ab3dmot.md`` §1 (no code copied): a 10-D
constant-velocity Kalman filter per track (:mod:`flowmot.track.kalman`),
orientation correction before each update, 3D IoU >= 0.01 with Hungarian
matching, ``min_hits = 3``, ``max_age = 2``, no ego-motion compensation, and
a time step of one frame whatever the frame rate — the weakness FlowMOT
exposes at 5 Hz. Order per frame: predict → associate → update → birth →
output/death.

**Output rule** (AB3DMOT's): a track is output if ``time_since_update <
max_age`` and (``hits >= min_hits`` or ``frame_count <= min_hits``), where
``hits`` counts all matches and ``frame_count`` the ``update`` calls since
construction or :meth:`reset`. Its box is the filter state (posterior when
matched, prediction when coasting); score, 2D box and alpha are the last
matched detection's. A track dies once ``time_since_update >= max_age``.

We run it in the LiDAR frame instead of KITTI's camera frame: the filter is
linear and frame-agnostic, and the orientation correction only compares
headings, so this changes nothing but the I/O.

``AB3DMOTTracker(told_frame_gap=True)`` is the *told-Δt* variant (CLI
``--tracker ab3dmot-dt``, not part of the original): its transition uses the
real number of source frames since the previous update (``frame_gap``), so
after a dropped frame it predicts two steps ahead. With a constant gap (plain
5 Hz) it behaves almost like the original, since a unit-step filter just
learns its velocity per update; it differs where gaps vary (frame drops).
"""

from __future__ import annotations

import time

import numpy as np

from flowmot.boxes import wrap_angle
from flowmot.errors import InputError
from flowmot.track import kalman
from flowmot.track.association import associate
from flowmot.track.tracklet import FrameDetections, FrameTracklets, TrackerTiming

_MIN_SIZE = 1e-3  # [m] floor for l, w, h when a state is turned into a box


def correct_orientation(theta_pred: np.ndarray, theta_obs: np.ndarray) -> np.ndarray:
    """AB3DMOT's orientation correction of the predicted heading before an update.

    Both angles are wrapped to [-pi, pi); if they differ by more than pi/2 (and
    less than 3pi/2) the prediction is turned by pi and re-wrapped; if they
    then differ by 3pi/2 or more the prediction is shifted by 2pi towards the
    observation. Afterwards the two differ by at most pi/2, so a detector
    heading flipped by pi does not spin the filter.

    Returns:
        The corrected predicted headings (may lie outside [-pi, pi) by design).
    """
    pred = np.asarray(wrap_angle(np.asarray(theta_pred, dtype=np.float64)), dtype=np.float64)
    obs = np.asarray(wrap_angle(np.asarray(theta_obs, dtype=np.float64)), dtype=np.float64)
    gap = np.abs(obs - pred)
    flip = (gap > np.pi / 2) & (gap < 3 * np.pi / 2)
    pred = np.where(flip, np.asarray(wrap_angle(pred + np.pi)), pred)
    gap = np.abs(obs - pred)
    far = gap >= 3 * np.pi / 2
    pred = np.where(far, pred + np.where(obs > 0, 2 * np.pi, -2 * np.pi), pred)
    return pred


def _original_rows(rows: np.ndarray, det_index: np.ndarray) -> np.ndarray:
    """Map rows of the sanitised detections (-1 = none) back to the caller's rows."""
    out = np.full(len(rows), -1, dtype=np.int64)
    ok = rows >= 0
    out[ok] = det_index[rows[ok]]
    return out


def state_to_boxes(x: np.ndarray) -> np.ndarray:
    """``(T, 10)`` states ``[x, y, z, θ, l, w, h, ...]`` -> ``(T, 7)`` boxes (yaw last)."""
    boxes = x[:, [0, 1, 2, 4, 5, 6, 3]].copy()
    boxes[:, 3:6] = np.maximum(boxes[:, 3:6], _MIN_SIZE)
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    return boxes


def boxes_to_measurements(boxes: np.ndarray) -> np.ndarray:
    """``(N, 7)`` boxes -> ``(N, 7)`` measurements ``[x, y, z, θ, l, w, h]``."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 7)[:, [0, 1, 2, 6, 3, 4, 5]]


class AB3DMOTTracker:
    """Online AB3DMOT (2020) tracker for one sequence and category.

    Args:
        max_age: a track dies once this many updates passed without a match.
        min_hits: matches (in total) before a track is output.
        iou_min: smallest 3D IoU accepted in association.
        frame_dt: frame steps per update of the motion model when no gap is
            told; 1 is the original (never told the frame rate).
        told_frame_gap: use ``update(..., frame_gap=k)`` as the time step
            (the told-Δt variant); the original ignores it.
    """

    def __init__(
        self,
        *,
        max_age: int = 2,
        min_hits: int = 3,
        iou_min: float = 0.01,
        frame_dt: float = 1.0,
        told_frame_gap: bool = False,
    ) -> None:
        if max_age < 1 or min_hits < 0 or not frame_dt > 0:
            raise InputError("AB3DMOTTracker: need max_age >= 1, min_hits >= 0, frame_dt > 0")
        self.max_age = int(max_age)
        self.min_hits = int(min_hits)
        self.iou_min = float(iou_min)
        self.frame_dt = float(frame_dt)
        self.told_frame_gap = bool(told_frame_gap)
        self._f = kalman.transition_matrix(self.frame_dt)
        self.timing = TrackerTiming()
        self.reset()

    def config(self) -> dict:
        """The parameters, for run records."""
        name = "ab3dmot-dt" if self.told_frame_gap or self.frame_dt != 1.0 else "ab3dmot"
        return {"tracker": name, "max_age": self.max_age, "min_hits": self.min_hits,
                "iou_min": self.iou_min, "frame_dt": self.frame_dt,
                "told_frame_gap": self.told_frame_gap,
                "P0_diag": np.diag(kalman.P0).tolist(), "Q_diag": np.diag(kalman.Q).tolist(),
                "R_diag": np.diag(kalman.R).tolist(), "ego_compensation": False}

    def reset(self) -> None:
        """Forget every track (start of a new sequence)."""
        self._x = np.zeros((0, kalman.STATE_DIM))
        self._p = np.zeros((0, kalman.STATE_DIM, kalman.STATE_DIM))
        self._ids = np.zeros(0, dtype=np.int64)
        self._hits = np.zeros(0, dtype=np.int64)
        self._since_update = np.zeros(0, dtype=np.int64)
        self._score = np.zeros(0)
        self._bbox_2d = np.zeros((0, 4))
        self._alpha = np.zeros(0)
        self._category: list[str] = []
        self._frame = 0
        self._next_id = 1

    def update(
        self,
        detections: FrameDetections,
        points: np.ndarray | None = None,
        flow: np.ndarray | None = None,
        frame_gap: int | None = None,
    ) -> FrameTracklets:
        """Advance one frame.

        ``points`` and ``flow`` are accepted and ignored (AB3DMOT uses boxes
        only). ``frame_gap`` (source frames since the previous update) is used
        only by the told-Δt variant.
        """
        del points, flow
        start = time.perf_counter()
        self._frame += 1
        dets, det_index = detections.sanitized()

        transition = self._f
        if self.told_frame_gap and frame_gap is not None and frame_gap != self.frame_dt:
            if not frame_gap > 0:
                raise InputError(f"frame_gap must be positive, got {frame_gap}")
            transition = kalman.transition_matrix(float(frame_gap))
        self._x, self._p = kalman.predict(self._x, self._p, transition)
        self._x[:, 3] = wrap_angle(self._x[:, 3])
        self._since_update += 1

        result = associate(state_to_boxes(self._x), dets.boxes_lidar, self.iou_min)
        tracks, rows = result.matches[:, 0], result.matches[:, 1]
        matched = np.full(len(self._ids), -1, dtype=np.int64)
        if len(tracks):
            z = boxes_to_measurements(dets.boxes_lidar[rows])
            z[:, 3] = wrap_angle(z[:, 3])  # the correction compares wrapped headings
            x_m = self._x[tracks]
            x_m[:, 3] = correct_orientation(x_m[:, 3], z[:, 3])
            x_m, p_m = kalman.update(x_m, self._p[tracks], z)
            x_m[:, 3] = wrap_angle(x_m[:, 3])
            self._x[tracks], self._p[tracks] = x_m, p_m
            self._since_update[tracks] = 0
            self._hits[tracks] += 1
            self._score[tracks] = dets.scores[rows]
            self._bbox_2d[tracks] = dets.bbox_2d[rows]
            self._alpha[tracks] = dets.alpha[rows]
            for track, row in zip(tracks, rows, strict=True):
                self._category[track] = dets.categories[row]
            matched[tracks] = rows
        self._birth(dets, result.unmatched_detections)
        matched = np.concatenate([matched, result.unmatched_detections])

        # a filter that went non-finite (it cannot with finite inputs) is dropped, never output
        finite = np.isfinite(self._x).all(axis=1) & np.isfinite(self._p).all(axis=(1, 2))
        show = (self._since_update < self.max_age) & (
            (self._hits >= self.min_hits) | (self._frame <= self.min_hits)
        ) & finite
        out_index = np.flatnonzero(show)
        tracklets = FrameTracklets(
            self._ids[out_index].copy(),
            state_to_boxes(self._x[out_index]),
            self._score[out_index].copy(),
            [self._category[i] for i in out_index],
            self._bbox_2d[out_index].copy(),
            self._alpha[out_index].copy(),
            _original_rows(matched[out_index], det_index),
        )
        self._keep((self._since_update < self.max_age) & finite)

        self.timing.frames += 1
        self.timing.tracker_s += time.perf_counter() - start
        return tracklets

    def _birth(self, dets: FrameDetections, rows: np.ndarray) -> None:
        x_new, p_new = kalman.initial_state(boxes_to_measurements(dets.boxes_lidar[rows]))
        n = len(rows)
        self._x = np.concatenate([self._x, x_new])
        self._p = np.concatenate([self._p, p_new])
        self._ids = np.concatenate([self._ids, np.arange(self._next_id, self._next_id + n)])
        self._next_id += n
        self._hits = np.concatenate([self._hits, np.ones(n, dtype=np.int64)])
        self._since_update = np.concatenate([self._since_update, np.zeros(n, dtype=np.int64)])
        self._score = np.concatenate([self._score, dets.scores[rows]])
        self._bbox_2d = np.concatenate([self._bbox_2d, dets.bbox_2d[rows].reshape(-1, 4)])
        self._alpha = np.concatenate([self._alpha, dets.alpha[rows]])
        self._category += [dets.categories[r] for r in rows]

    def _keep(self, mask: np.ndarray) -> None:
        index = np.flatnonzero(mask)
        self._x, self._p = self._x[index], self._p[index]
        self._ids, self._hits = self._ids[index], self._hits[index]
        self._since_update = self._since_update[index]
        self._score, self._bbox_2d = self._score[index], self._bbox_2d[index]
        self._alpha = self._alpha[index]
        self._category = [self._category[i] for i in index]
