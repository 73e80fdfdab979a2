"""Per-frame detections and tracklets: small columnar dataclasses of arrays.

Both trackers take a :class:`FrameDetections` per frame and return a
:class:`FrameTracklets`. All 3D boxes are ``(N, 7)`` ``[x, y, z, l, w, h, yaw]``
in the LiDAR frame of the frame they belong to (see :mod:`flowmot.boxes`).
The 2D image box and the observation angle ``alpha`` are carried only so that
results can be written in KITTI tracking format; the trackers never use them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flowmot.boxes import wrap_angle
from flowmot.errors import InputError

NO_BBOX_2D = -1.0  # placeholder for an unknown 2D box corner (KITTI's convention)
NO_ALPHA = -10.0  # KITTI's placeholder for an unknown alpha


@dataclass(frozen=True)
class FrameDetections:
    """The detections of one frame, columnar.

    Attributes:
        boxes_lidar: ``(N, 7)`` float64 boxes, LiDAR frame.
        scores: ``(N,)`` detector confidences (any real range, e.g. PointRCNN logits).
        categories: ``N`` KITTI class names.
        bbox_2d: ``(N, 4)`` image boxes ``x1, y1, x2, y2`` in pixels (-1 if unknown).
        alpha: ``(N,)`` KITTI observation angles (-10 if unknown).
    """

    boxes_lidar: np.ndarray
    scores: np.ndarray
    categories: list[str]
    bbox_2d: np.ndarray
    alpha: np.ndarray

    def __len__(self) -> int:
        return int(self.boxes_lidar.shape[0])

    @classmethod
    def empty(cls) -> FrameDetections:
        """No detections."""
        return cls.from_boxes(np.zeros((0, 7)))

    @classmethod
    def from_boxes(
        cls,
        boxes_lidar: np.ndarray,
        scores: np.ndarray | Sequence[float] | None = None,
        categories: Sequence[str] | str = "Car",
        bbox_2d: np.ndarray | None = None,
        alpha: np.ndarray | Sequence[float] | None = None,
    ) -> FrameDetections:
        """Build from arrays, filling what is missing (score 1, no 2D box, no alpha).

        Shapes are checked; values are not (see :meth:`sanitized`).

        Raises:
            InputError: a shape does not match the number of boxes.
        """
        boxes = np.asarray(boxes_lidar, dtype=np.float64)
        if boxes.size == 0:
            boxes = boxes.reshape(0, 7)
        if boxes.ndim == 1 and boxes.shape[0] == 7:
            boxes = boxes[None, :]
        if boxes.ndim != 2 or boxes.shape[1] != 7:
            raise InputError(f"detections: expected (N, 7) boxes, got shape {boxes.shape}")
        n = boxes.shape[0]
        score = np.ones(n) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
        cats = [categories] * n if isinstance(categories, str) else [str(c) for c in categories]
        box2d = (
            np.full((n, 4), NO_BBOX_2D)
            if bbox_2d is None
            else np.asarray(bbox_2d, dtype=np.float64).reshape(-1, 4)
        )
        alp = np.full(n, NO_ALPHA) if alpha is None else np.asarray(alpha, np.float64).reshape(-1)
        for name, length in (("scores", len(score)), ("categories", len(cats)),
                             ("bbox_2d", len(box2d)), ("alpha", len(alp))):
            if length != n:
                raise InputError(f"detections: {name} has {length} rows for {n} boxes")
        return cls(boxes, score, cats, box2d, alp)

    def select(self, index: np.ndarray) -> FrameDetections:
        """Rows by boolean mask or integer index."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return FrameDetections(
            self.boxes_lidar[index],
            self.scores[index],
            [self.categories[i] for i in index],
            self.bbox_2d[index],
            self.alpha[index],
        )

    def valid_mask(self) -> np.ndarray:
        """Rows a tracker can use: finite box and score, positive l, w, h."""
        boxes = self.boxes_lidar
        return (
            np.isfinite(boxes).all(axis=1)
            & (boxes[:, 3:6] > 0).all(axis=1)
            & np.isfinite(self.scores)
        )

    def sanitized(self) -> tuple[FrameDetections, np.ndarray]:
        """Drop unusable rows (NaN/inf box or score, non-positive size); wrap yaw to [-pi, pi).

        Non-finite 2D boxes and alphas are replaced by KITTI's placeholders
        rather than dropping the row, since trackers never read them.

        Returns:
            The clean detections and the original index of each kept row.
        """
        keep = np.flatnonzero(self.valid_mask())
        clean = self.select(keep)
        boxes = clean.boxes_lidar.copy()
        boxes[:, 6] = wrap_angle(boxes[:, 6])
        bbox = np.where(np.isfinite(clean.bbox_2d), clean.bbox_2d, NO_BBOX_2D)
        alpha = np.where(np.isfinite(clean.alpha), clean.alpha, NO_ALPHA)
        return FrameDetections(boxes, clean.scores, clean.categories, bbox, alpha), keep


@dataclass(frozen=True)
class FrameTracklets:
    """The tracklets a tracker outputs for one frame, columnar.

    Attributes:
        track_ids: ``(K,)`` int64 identities, >= 1, unique within a tracker.
        boxes_lidar: ``(K, 7)`` boxes in this frame's LiDAR frame (never NaN).
        scores: ``(K,)`` score of the last matched detection.
        categories: ``K`` class names.
        bbox_2d: ``(K, 4)`` 2D box of the last matched detection.
        alpha: ``(K,)`` alpha of the last matched detection.
        detection_index: ``(K,)`` index of the detection matched this frame
            (in the ``detections`` passed to ``update``), -1 when coasting.
    """

    track_ids: np.ndarray
    boxes_lidar: np.ndarray
    scores: np.ndarray
    categories: list[str]
    bbox_2d: np.ndarray
    alpha: np.ndarray
    detection_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.track_ids.shape[0])

    @classmethod
    def empty(cls) -> FrameTracklets:
        return cls(np.zeros(0, np.int64), np.zeros((0, 7)), np.zeros(0), [], np.zeros((0, 4)),
                   np.zeros(0), np.zeros(0, np.int64))

    @classmethod
    def stack(
        cls,
        track_ids: Sequence[int],
        boxes_lidar: Sequence[np.ndarray],
        scores: Sequence[float],
        categories: Sequence[str],
        bbox_2d: Sequence[np.ndarray],
        alpha: Sequence[float],
        detection_index: Sequence[int],
    ) -> FrameTracklets:
        """Build from per-tracklet lists."""
        if len(track_ids) == 0:
            return cls.empty()
        return cls(
            np.asarray(track_ids, dtype=np.int64),
            np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7),
            np.asarray(scores, dtype=np.float64),
            list(categories),
            np.asarray(bbox_2d, dtype=np.float64).reshape(-1, 4),
            np.asarray(alpha, dtype=np.float64),
            np.asarray(detection_index, dtype=np.int64),
        )


@dataclass
class TrackerTiming:
    """Wall time spent inside a tracker's ``update`` (scene flow is computed outside it).

    Attributes:
        frames: ``update`` calls.
        tracker_s: seconds in ``update``.
    """

    frames: int = 0
    tracker_s: float = 0.0

    @property
    def tracker_fps(self) -> float:
        return self.frames / self.tracker_s if self.tracker_s > 0 else float("inf")
