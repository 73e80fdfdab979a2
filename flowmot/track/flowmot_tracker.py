"""The FlowMOT tracker (Zhai et al., paper §III-B/C), stepped online one frame at a time.

Per frame t:

1. **Motion estimation**: scene flow from frame t-1's non-ground points to
   frame t's, passed in (the online loop, ``flowmot.online``, gets it from a flow
   source; the tracker holds no estimator).
2. **Instance prediction**: each tracklet's box of frame t-1 moves by the
   mean flow of the t-1 points inside it (Δx, Δy, Δz) and turns by Δθ from a
   constant angular-velocity model over its observed headings. **Fallback**:
   a box holding fewer than ``min_points`` points (occluded, far away, or no
   flow this frame) moves by the tracklet's last realised offset instead
   (constant velocity in the LiDAR frame; zero for a tracklet born last frame).
3. **Data association**: 3D IoU between predicted boxes and detections,
   Hungarian, pairs below ``iou_min`` rejected.
4. **ID propagation**: a matched tracklet takes the detection's box, score,
   2D box and alpha (the paper trusts detections fully).
5. **Birth/death**: an unmatched detection starts a *tentative* tracklet,
   confirmed after ``min_det`` consecutive matches (the first included); a
   tentative tracklet that misses a frame is dropped. An unmatched confirmed
   tracklet keeps its flow-propagated box and survives up to ``max_mis``
   consecutive missed frames; at the next miss it ends.

**Output rule** (mirrors AB3DMOT's for comparability): every confirmed
tracklet alive this frame, coasting ones included (with their propagated box
and the last matched detection's score, 2D box and alpha); during the first
``min_det`` frames after construction or :meth:`reset` tentative tracklets
are output too, as AB3DMOT outputs every track while ``frame_count <=
min_hits``. One parameter set for every category, as the paper argues.

Bad input never stops tracking: detections with NaN/inf boxes or scores or
non-positive sizes are dropped, points or flow with NaN are ignored, a frame
without detections or points just coasts, so no output box is ever NaN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flowmot.boxes import wrap_angle
from flowmot.errors import InputError
from flowmot.track.association import associate
from flowmot.track.motion import mean_flow_in_boxes, yaw_rate
from flowmot.track.tracklet import FrameDetections, FrameTracklets, TrackerTiming


@dataclass
class _Tracklet:
    track_id: int
    box_lidar: np.ndarray
    score: float
    category: str
    bbox_2d: np.ndarray
    alpha: float
    hits: int = 1
    misses: int = 0
    confirmed: bool = False
    offset_lidar: np.ndarray = field(default_factory=lambda: np.zeros(3))
    obs_frames: list[int] = field(default_factory=list)
    obs_yaws: list[float] = field(default_factory=list)
    yaw_rate: float = 0.0  # [rad/frame step], refitted at each match


class FlowMOTTracker:
    """Online FlowMOT tracker for one sequence and category.

    Args:
        max_mis: missed frames a confirmed tracklet survives (paper: 2).
        min_det: consecutive matches before a tracklet is born (paper: 3).
        iou_min: smallest 3D IoU accepted in association (paper: 0.01).
        min_points: fewest flow points in a box for the flow offset to be used.
        yaw_window: number of latest observed headings the angular velocity
            is fitted to (2 = last change only).
    """

    def __init__(
        self,
        *,
        max_mis: int = 2,
        min_det: int = 3,
        iou_min: float = 0.01,
        min_points: int = 3,
        yaw_window: int = 3,
    ) -> None:
        if max_mis < 0 or min_det < 1 or min_points < 1 or yaw_window < 2:
            raise InputError(
                "FlowMOTTracker: need max_mis >= 0, min_det >= 1, min_points >= 1, yaw_window >= 2"
            )
        self.max_mis = int(max_mis)
        self.min_det = int(min_det)
        self.iou_min = float(iou_min)
        self.min_points = int(min_points)
        self.yaw_window = int(yaw_window)
        self.timing = TrackerTiming()
        self.reset()

    def config(self) -> dict:
        """The parameters, for run records."""
        return {"tracker": "flowmot", "max_mis": self.max_mis, "min_det": self.min_det,
                "iou_min": self.iou_min, "min_points": self.min_points,
                "yaw_window": self.yaw_window}

    def reset(self) -> None:
        """Forget all tracklets and the previous points (start of a new sequence)."""
        self._tracklets: list[_Tracklet] = []
        self._points_prev: np.ndarray | None = None
        self._frame = 0
        self._next_id = 1
        self.flow_predictions = 0  # tracklets predicted from flow, over the run
        self.fallback_predictions = 0  # tracklets predicted by the fallback, over the run

    def update(
        self,
        detections: FrameDetections,
        points: np.ndarray | None = None,
        flow: np.ndarray | None = None,
        frame_gap: int | None = None,
    ) -> FrameTracklets:
        """Advance one frame.

        Args:
            detections: this frame's detections (LiDAR frame).
            points: this frame's non-ground points ``(N, >=3)`` (LiDAR frame),
                kept as "previous points" for the next call; ``None`` if none.
            flow: ``(N_prev, 3)`` scene flow of the previous call's ``points``
                into this frame; ``None``: every tracklet is predicted by the fallback.
            frame_gap: accepted for a uniform interface and ignored: FlowMOT
                is never told time; the flow of the actual frame pair carries it.

        Returns:
            The tracklets output for this frame (see the module's output rule).

        Raises:
            InputError: ``points`` is not ``(N, >=3)``, or ``flow`` does not
                have one row per previous point.
        """
        del frame_gap
        start = time.perf_counter()
        self._frame += 1
        dets, det_index = detections.sanitized()
        points_now = None if points is None else np.asarray(points, dtype=np.float64)
        if points_now is not None and (points_now.ndim != 2 or points_now.shape[1] < 3):
            if points_now.size:
                raise InputError(f"points: expected an (N, >=3) array, got {points_now.shape}")
            points_now = np.zeros((0, 3))
        prev = self._points_prev
        if flow is not None:
            flow = np.asarray(flow)  # float32 from estimators is fine: means are taken in float64
            if prev is None:
                flow = None  # no previous points to attach it to (first frame)
            elif flow.shape != (len(prev), 3):
                raise InputError(
                    f"flow: expected shape ({len(prev)}, 3) for the previous points, "
                    f"got {flow.shape}"
                )

        predicted = self._predict(prev, flow)
        assignment = associate(predicted, dets.boxes_lidar, self.iou_min)
        matched_det = self._update_matched(assignment.matches, dets)
        self._coast_or_end(assignment.unmatched_tracks, predicted)
        matched_det.update(self._birth(assignment.unmatched_detections, dets))
        self._points_prev = points_now
        tracklets = self._output(matched_det, det_index)

        self.timing.frames += 1
        self.timing.tracker_s += time.perf_counter() - start
        return tracklets

    def flow_boxes(self) -> np.ndarray:
        """``(T, 7)`` boxes (previous frame, LiDAR) whose points' flow the next
        :meth:`update` reads: only those rows of ``flow`` are used."""
        if not self._tracklets:
            return np.zeros((0, 7))
        return np.array([t.box_lidar for t in self._tracklets])

    def _predict(self, points_prev: np.ndarray | None, flow: np.ndarray | None) -> np.ndarray:
        """Predicted boxes ``(T, 7)`` of every tracklet in this frame's LiDAR frame."""
        if not self._tracklets:
            return np.zeros((0, 7))
        boxes = np.array([t.box_lidar for t in self._tracklets])
        translation = np.array([t.offset_lidar for t in self._tracklets])
        if points_prev is not None and flow is not None:
            mean_flow, counts = mean_flow_in_boxes(points_prev, flow, boxes)
            use_flow = counts >= self.min_points
            translation[use_flow] = mean_flow[use_flow]
            self.flow_predictions += int(use_flow.sum())
            self.fallback_predictions += int((~use_flow).sum())
        else:
            self.fallback_predictions += len(boxes)
        predicted = boxes.copy()
        predicted[:, 0:3] += translation
        # one step from the box's frame (t-1) to this one
        predicted[:, 6] += [t.yaw_rate for t in self._tracklets]
        predicted[:, 6] = wrap_angle(predicted[:, 6])
        bad = ~np.isfinite(predicted).all(axis=1)
        predicted[bad] = boxes[bad]
        return predicted

    def _update_matched(self, matches: np.ndarray, dets: FrameDetections) -> dict[int, int]:
        """ID propagation: each matched tracklet takes its detection's box, score, 2D box and
        alpha, and refits its yaw rate. Returns {track id: detection row}."""
        tracks, rows = matches[:, 0].tolist(), matches[:, 1].tolist()
        keep_obs = 1 - self.yaw_window
        matched_det: dict[int, int] = {}
        for track_index, row in zip(tracks, rows, strict=True):
            tracklet = self._tracklets[track_index]
            box = dets.boxes_lidar[row].copy()
            tracklet.offset_lidar = box[0:3] - tracklet.box_lidar[0:3]
            tracklet.box_lidar = box
            tracklet.score = float(dets.scores[row])
            tracklet.category = dets.categories[row]
            tracklet.bbox_2d = dets.bbox_2d[row].copy()
            tracklet.alpha = float(dets.alpha[row])
            tracklet.misses = 0
            tracklet.hits += 1
            tracklet.confirmed = tracklet.confirmed or tracklet.hits >= self.min_det
            tracklet.obs_frames = tracklet.obs_frames[keep_obs:] + [self._frame]
            tracklet.obs_yaws = tracklet.obs_yaws[keep_obs:] + [float(box[6])]
            tracklet.yaw_rate = yaw_rate(tracklet.obs_frames, tracklet.obs_yaws)
            matched_det[tracklet.track_id] = row
        return matched_det

    def _coast_or_end(self, unmatched_tracks: np.ndarray, predicted: np.ndarray) -> None:
        """Death: an unmatched tracklet keeps its predicted box and one more miss; a tentative
        one, or a confirmed one past ``max_mis`` misses, ends."""
        dead = set()
        for track_index in unmatched_tracks.tolist():
            tracklet = self._tracklets[track_index]
            tracklet.offset_lidar = predicted[track_index, 0:3] - tracklet.box_lidar[0:3]
            tracklet.box_lidar = predicted[track_index].copy()
            tracklet.misses += 1
            if not tracklet.confirmed or tracklet.misses > self.max_mis:
                dead.add(track_index)
        if dead:
            self._tracklets = [t for i, t in enumerate(self._tracklets) if i not in dead]

    def _birth(self, rows: np.ndarray, dets: FrameDetections) -> dict[int, int]:
        """A tentative tracklet per unmatched detection row. Returns {track id: row}."""
        born: dict[int, int] = {}
        for row in rows.tolist():
            box = dets.boxes_lidar[row].copy()
            tracklet = _Tracklet(
                track_id=self._next_id,
                box_lidar=box,
                score=float(dets.scores[row]),
                category=dets.categories[row],
                bbox_2d=dets.bbox_2d[row].copy(),
                alpha=float(dets.alpha[row]),
                confirmed=self.min_det <= 1,
                obs_frames=[self._frame],
                obs_yaws=[float(box[6])],
            )
            self._next_id += 1
            self._tracklets.append(tracklet)
            born[tracklet.track_id] = row
        return born

    def _output(self, matched_det: dict[int, int], det_index: np.ndarray) -> FrameTracklets:
        early = self._frame <= self.min_det
        chosen = [t for t in self._tracklets if t.confirmed or early]
        return FrameTracklets.stack(
            [t.track_id for t in chosen],
            [t.box_lidar for t in chosen],
            [t.score for t in chosen],
            [t.category for t in chosen],
            [t.bbox_2d for t in chosen],
            [t.alpha for t in chosen],
            [int(det_index[matched_det[t.track_id]]) if t.track_id in matched_det else -1
             for t in chosen],
        )
