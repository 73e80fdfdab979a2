"""The AB3DMOT baseline (Weng et al., IROS 2020 version), re-implemented from the facts.

Facts from AB3DMOT's 2020 code (no code copied): a 10-D constant-velocity
Kalman filter per track (:mod:`flowmot.track.kalman`), orientation correction
before each update, 3D IoU >= 0.01 with Hungarian matching, ``min_hits = 3``,
``max_age = 2``, no ego-motion compensation, and a time step of one frame
whatever the frame rate — the weakness FlowMOT exposes at 5 Hz. Order per
frame: predict → associate → update → birth → output/death.

**State** (AB3DMOT's): ``[x, y, z, θ, l, w, h, vx, vy, vz]`` with ``(x, y, z)``
the box's **bottom-face centre** (KITTI's ``location``), not its centre. We
hold it in the LiDAR frame, the bottom taken along the LiDAR z axis as
:mod:`flowmot.kitti.convert` does, so it is the exact rigid image of KITTI's
camera ``location``. The position/velocity blocks of ``P0``, ``Q`` and ``R``
are multiples of the identity, so the filter commutes with that rigid map and
its positions equal AB3DMOT's camera-frame ones (to float rounding). The
heading is the LiDAR yaw; it maps to KITTI's ``rotation_y`` affinely up to
the camera's small tilt (at most 1e-4 rad on KITTI's calibrations), so headings
agree with AB3DMOT's to that figure. Filtering the box centre instead is not
the same filter: the centre mixes the position (with velocity) and ``h``
(without), which the filter treats with different gains.

**First frame** (AB3DMOT's driver): ``frame_count`` starts at 1 on the first
``update`` that is given a detection row (AB3DMOT's ``main.py`` loops from the
first frame of the sequence's detection file); earlier calls return nothing
and count nothing.

**Output rule** (AB3DMOT's): a track is output if ``time_since_update <
max_age`` and (``hits >= min_hits`` or ``frame_count <= min_hits``), where
``hits`` counts all matches. Its box is the filter state (posterior when
matched, prediction when coasting); score, 2D box and alpha are the last
matched detection's. A track dies once ``time_since_update >= max_age``.
New tracks are born in AB3DMOT's order (unassigned detections ascending, then
those whose assigned pair fell below ``iou_min``), so identities agree too.

The association is AB3DMOT's too: the IoU matrix rounded to float32, solved
with detections as rows (:func:`assign_as_ab3dmot`). Where we differ from
AB3DMOT's code, on purpose: the 3D IoU is exact (:func:`flowmot.boxes.iou3d`;
AB3DMOT's clipping gives wrong values for identical or edge-touching boxes and
can raise on degenerate overlaps). AB3DMOT's driver also stops at the last
frame with a detection, so it never outputs the coasting frame after it; an
online tracker does not know which frame is last, and outputs it. On jittered
real KITTI labels and on the detector replay the rows equal those of
AB3DMOT's own code (docs/tracking.md gives the figures).

``AB3DMOTTracker(told_frame_gap=True)`` is the *told-Δt* variant (CLI
``--tracker ab3dmot-dt``, not part of the original): its transition uses the
real number of source frames since the previous update (``frame_gap``), so
after a dropped frame it predicts two steps ahead. With a constant gap (plain
5 Hz) it behaves almost like the original, since a unit-step filter just
learns its velocity per update; it differs where gaps vary (frame drops).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np

from flowmot.boxes import iou3d, wrap_angle
from flowmot.errors import InputError
from flowmot.track import kalman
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
    """``(T, 10)`` states ``[x, y, z_bottom, θ, l, w, h, ...]`` -> ``(T, 7)`` centre boxes.

    The centre is the bottom-face centre raised by the state's ``h/2`` (before
    the size floor, so a written box's bottom is the state's bottom).
    """
    boxes = x[:, [0, 1, 2, 4, 5, 6, 3]].copy()
    boxes[:, 2] += x[:, 6] / 2
    boxes[:, 3:6] = np.maximum(boxes[:, 3:6], _MIN_SIZE)
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    return boxes


def boxes_to_measurements(boxes: np.ndarray) -> np.ndarray:
    """``(N, 7)`` centre boxes -> ``(N, 7)`` measurements ``[x, y, z_bottom, θ, l, w, h]``."""
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)[:, [0, 1, 2, 6, 3, 4, 5]].copy()
    z[:, 2] -= z[:, 6] / 2
    return z


def assign_as_ab3dmot(iou_dets_tracks: np.ndarray,
                      iou_min: float) -> tuple[np.ndarray, np.ndarray]:
    """AB3DMOT's association on a ``(M detections, T tracks)`` IoU matrix.

    The matrix is rounded to float32 and solved by Hungarian matching on its
    negation, detections as rows, as AB3DMOT does (which decides ties); pairs
    below ``iou_min`` are dropped.

    Returns:
        ``(K, 2)`` accepted ``(track, detection)`` pairs, and the unmatched
        detections in the order AB3DMOT starts their tracks: those the solution
        left unassigned (ascending), then those whose pair fell below ``iou_min``.
    """
    iou = np.asarray(iou_dets_tracks, dtype=np.float32)
    n_dets, n_tracks = iou.shape
    if not (n_dets and n_tracks):
        return np.zeros((0, 2), dtype=np.int64), np.arange(n_dets, dtype=np.int64)
    from scipy.optimize import linear_sum_assignment  # lazy: keeps `--help` fast

    det_rows, track_cols = linear_sum_assignment(-iou)
    keep = ~(iou[det_rows, track_cols] < iou_min)
    matches = np.stack([track_cols[keep], det_rows[keep]], axis=1).astype(np.int64)
    free = np.setdiff1d(np.arange(n_dets), det_rows)
    return matches, np.concatenate([free, det_rows[~keep]]).astype(np.int64)


@dataclass
class TrackTable:
    """AB3DMOT's tracks as one columnar table: row ``i`` of every column is track ``i``.

    Columns: ``x`` (T, 10) Kalman states, ``p`` (T, 10, 10) covariances, ``ids``, ``hits``
    (matches in total), ``since_update`` (updates since the last match), and the last
    matched detection's ``score``, ``bbox_2d`` (T, 4), ``alpha`` and ``category`` (object
    array of class names). Rows are selected and appended as a whole, so no column can
    fall out of step with the others.
    """

    x: np.ndarray
    p: np.ndarray
    ids: np.ndarray
    hits: np.ndarray
    since_update: np.ndarray
    score: np.ndarray
    bbox_2d: np.ndarray
    alpha: np.ndarray
    category: np.ndarray

    @classmethod
    def empty(cls) -> TrackTable:
        return cls(
            np.zeros((0, kalman.STATE_DIM)), np.zeros((0, kalman.STATE_DIM, kalman.STATE_DIM)),
            np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
            np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 4)), np.zeros(0),
            np.zeros(0, dtype=object),
        )

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, index: np.ndarray) -> TrackTable:
        """The rows ``index`` (integer positions), in that order."""
        return TrackTable(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def append(self, other: TrackTable) -> TrackTable:
        """This table's rows followed by ``other``'s."""
        return TrackTable(**{f.name: np.concatenate([getattr(self, f.name),
                                                     getattr(other, f.name)])
                             for f in fields(self)})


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
        self._tracks = TrackTable.empty()
        self._frame = 0  # AB3DMOT's frame_count: updates since the first one with a detection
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
        if self._frame == 0 and len(detections) == 0:  # before AB3DMOT's first frame
            self.timing.frames += 1
            self.timing.tracker_s += time.perf_counter() - start
            return FrameTracklets.empty()
        self._frame += 1
        dets, det_index = detections.sanitized()

        transition = self._f
        if self.told_frame_gap and frame_gap is not None and frame_gap != self.frame_dt:
            if not frame_gap > 0:
                raise InputError(f"frame_gap must be positive, got {frame_gap}")
            transition = kalman.transition_matrix(float(frame_gap))
        t = self._tracks
        t.x, t.p = kalman.predict(t.x, t.p, transition)
        t.x[:, 3] = wrap_angle(t.x[:, 3])
        t.since_update += 1

        predicted = state_to_boxes(t.x)
        iou = (iou3d(dets.boxes_lidar, predicted) if len(t) and len(dets)
               else np.zeros((len(dets), len(t))))
        matches, newborn = assign_as_ab3dmot(iou, self.iou_min)
        matched = self._update_matched(matches, dets)
        self._tracks = t = t.append(self._born(dets, newborn))
        matched = np.concatenate([matched, newborn])

        # a filter that went non-finite (it cannot with finite inputs) is dropped, never output
        finite = np.isfinite(t.x).all(axis=1) & np.isfinite(t.p).all(axis=(1, 2))
        show = (t.since_update < self.max_age) & (
            (t.hits >= self.min_hits) | (self._frame <= self.min_hits)
        ) & finite
        out = t.select(np.flatnonzero(show))
        tracklets = FrameTracklets(
            out.ids, state_to_boxes(out.x), out.score, list(out.category), out.bbox_2d,
            out.alpha, _original_rows(matched[show], det_index),
        )
        self._tracks = t.select(np.flatnonzero((t.since_update < self.max_age) & finite))

        self.timing.frames += 1
        self.timing.tracker_s += time.perf_counter() - start
        return tracklets

    def _update_matched(self, matches: np.ndarray, dets: FrameDetections) -> np.ndarray:
        """Kalman-update the matched tracks; returns each track's detection row (-1: none)."""
        t = self._tracks
        tracks, rows = matches[:, 0], matches[:, 1]
        matched = np.full(len(t), -1, dtype=np.int64)
        if len(tracks):
            z = boxes_to_measurements(dets.boxes_lidar[rows])
            z[:, 3] = wrap_angle(z[:, 3])  # the correction compares wrapped headings
            x_m = t.x[tracks]
            x_m[:, 3] = correct_orientation(x_m[:, 3], z[:, 3])
            x_m, p_m = kalman.update(x_m, t.p[tracks], z)
            x_m[:, 3] = wrap_angle(x_m[:, 3])
            t.x[tracks], t.p[tracks] = x_m, p_m
            t.since_update[tracks] = 0
            t.hits[tracks] += 1
            t.score[tracks] = dets.scores[rows]
            t.bbox_2d[tracks] = dets.bbox_2d[rows]
            t.alpha[tracks] = dets.alpha[rows]
            t.category[tracks] = [dets.categories[r] for r in rows]
            matched[tracks] = rows
        return matched

    def _born(self, dets: FrameDetections, rows: np.ndarray) -> TrackTable:
        """New tracks for the unmatched detection ``rows`` (one hit each)."""
        x_new, p_new = kalman.initial_state(boxes_to_measurements(dets.boxes_lidar[rows]))
        n = len(rows)
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        category = np.empty(n, dtype=object)
        category[:] = [dets.categories[r] for r in rows]
        return TrackTable(x_new, p_new, ids, np.ones(n, dtype=np.int64),
                          np.zeros(n, dtype=np.int64), dets.scores[rows].astype(float),
                          dets.bbox_2d[rows].reshape(-1, 4), dets.alpha[rows].astype(float),
                          category)
