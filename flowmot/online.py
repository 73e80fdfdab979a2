"""The online tracking loop: frames in, one tracked frame out per frame in, nothing written.

:class:`OnlineLoop` steps a tracker one :class:`Frame` at a time — prepare the frame's
cloud, get the scene flow of the previous kept cloud into this one from a
:class:`FlowSource`, step the tracker — and :func:`track_sequence` runs it over any
iterable of frames. Frames come from a KITTI-layout root (:func:`kitti_frames`: real or
simulated), from a live env (:func:`env_frames`, ``examples/live_env.py``) or from a
caller that builds them itself (the RL ``tracks`` observation, ``flowmot.rl``). The
tracking pipeline (``flowmot.pipeline``) adds files around this loop; this module
imports no pipeline, CLI or study. See docs/architecture.md ("Data flow").
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from flowmot import kitti, preprocess
from flowmot.cache import FlowCache
from flowmot.errors import InputError
from flowmot.track import TRACKERS, FrameDetections, FrameTracklets


@dataclass(frozen=True)
class Frame:
    """One sensor frame, in its LiDAR frame (x forward, y left, z up; metres).

    Attributes:
        index: frame id within the sequence (the gap between two kept ids is the
            frame step told to trackers that want it).
        detections: this frame's detections of the tracked category.
        points: the raw scan ``(N, >=3)``; ``None`` when the scan is missing (a dropped
            file) or not needed (a tracker that uses no flow).
        gt_boxes: ``(M, 7)`` ground-truth boxes, only for per-pair flow sources that
            need labels (the box oracle).
        gt_ids: ``(M,)`` their track ids.
        pose_world_lidar: ``(4, 4)`` world-from-LiDAR pose, when known (oxts, the env).
    """

    index: int
    detections: FrameDetections
    points: np.ndarray | None = None
    gt_boxes: np.ndarray | None = None
    gt_ids: np.ndarray | None = None
    pose_world_lidar: np.ndarray | None = None


@dataclass(frozen=True)
class TrackStep:
    """What :meth:`OnlineLoop.step` returns (and :func:`track_sequence` yields) per frame.

    Attributes:
        index: the frame's id.
        tracklets: the tracker's output for the frame (LiDAR frame).
        points: the frame's prepared points (by default non-ground, in the expanded
            field of view), or ``None`` when there is no flow source or no scan.
        flow: ``(N_prev, 3)`` scene flow of the previous kept frame's points into this
            frame, or ``None`` (first frame, a missing or empty cloud, no flow source).
        invalid_detections: detections the tracker drops (NaN boxes, non-positive sizes).
        points_missing: the tracker wanted points and the frame had none.
    """

    index: int
    tracklets: FrameTracklets
    points: np.ndarray | None
    flow: np.ndarray | None
    invalid_detections: int
    points_missing: bool


@dataclass
class LoopStats:
    """Seconds spent outside the tracker, summed over every frame given to the loop."""

    read_s: float = 0.0  # getting frames from their source (file reads, conversions)
    preprocess_s: float = 0.0  # preparing clouds (by default FoV crop and ground labelling)


#: [m] grown on each side of a tracklet's box when the loop asks for the flow of the points
#: near it (the tracker reads the points inside the box itself).
QUERY_MARGIN_M = 0.5


class FlowSource(Protocol):
    """Scene flow of the previous kept frame's points into the current frame.

    A source with ``answers_queries = True`` also takes ``query=``, a boolean mask of the
    ``prev_points`` whose flow is read; the other rows may come back NaN.
    """

    cache_key: str | None

    def flow(self, sequence: str, prev: Frame, prev_points: np.ndarray, frame: Frame,
             points: np.ndarray) -> np.ndarray:
        """``(len(prev_points), 3)`` flow; ``p + f`` lies in ``frame``'s LiDAR frame."""
        ...


class EstimatorFlow:
    """Flow from an estimator (``estimate(pc1, pc2)``), through a :class:`FlowCache`.

    Args:
        estimator: any object with ``estimate(pc1, pc2) -> (N1, 3)`` and ``cache_key``.
        cache: on-disk cache; ``None`` computes every pair (its ``stats`` still count).
    """

    def __init__(self, estimator: Any, cache: FlowCache | None = None) -> None:
        self.estimator = estimator
        self.cache = cache if cache is not None else FlowCache(None)
        self.cache_key = getattr(estimator, "cache_key", None)

    @property
    def answers_queries(self) -> bool:
        """Queries reach estimators that take them, when no on-disk cache is kept (a cache
        stores whole-cloud flow, for any later run)."""
        from flowmot.flow.base import Estimator

        return self.cache.root is None and isinstance(self.estimator, Estimator)

    def flow(self, sequence: str, prev: Frame, prev_points: np.ndarray, frame: Frame,
             points: np.ndarray, query: np.ndarray | None = None) -> np.ndarray:
        if query is None or not self.answers_queries:
            return self.cache.flow(self.estimator, sequence, prev.index, frame.index,
                                   prev_points, points)
        start = time.perf_counter()
        flow = self.estimator.estimate(prev_points, points, query=query)
        self.cache.stats.compute_s += time.perf_counter() - start
        self.cache.stats.misses += 1
        return flow


class PairFlow:
    """Flow from an estimator built per frame pair from the two :class:`Frame` objects.

    For registered estimators with ``per_pair=True`` (the box oracle, built from each
    pair's ground-truth boxes and ego motion): ``maker.for_pair(prev, frame)`` returns
    the pair's estimator.
    """

    def __init__(self, maker: Any, cache: FlowCache | None = None) -> None:
        self.maker = maker
        self.cache_key = getattr(maker, "cache_key", None)
        self.cache = cache if cache is not None else FlowCache(None)

    def flow(self, sequence: str, prev: Frame, prev_points: np.ndarray, frame: Frame,
             points: np.ndarray) -> np.ndarray:
        estimator = self.maker.for_pair(prev, frame)
        return self.cache.flow(estimator, sequence, prev.index, frame.index, prev_points, points)


def flow_source(name: str, cache: FlowCache | None = None, **options: Any) -> FlowSource:
    """The flow source of a registered estimator (``flowmot.flow.estimators.ESTIMATORS``).

    ``options`` go to the estimator's factory (``checkpoint``, ``device``, ...).
    """
    from flowmot.flow.estimators import ESTIMATORS, make_estimator, tracking_flows

    entry = ESTIMATORS.entry(name)
    if entry.needs_truth:
        raise InputError(f"flow estimator {name!r} needs the true flow of each pair "
                         f"(flowmot eval-flow); tracking takes one of "
                         f"{', '.join(tracking_flows())}")
    estimator = make_estimator(name, **options)
    return PairFlow(estimator, cache) if entry.per_pair else EstimatorFlow(estimator, cache)


class FieldOfView:
    """The default preparation of a frame's cloud for flow: :func:`preprocess.flow_input_points`
    (cut to the camera field of view widened by ``margin_deg``, ground removed)."""

    def __init__(self, half_fov_deg: float = preprocess.KITTI_HALF_FOV_DEG,
                 margin_deg: float = preprocess.DEFAULT_FOV_MARGIN_DEG) -> None:
        self.half_fov_deg, self.margin_deg = half_fov_deg, margin_deg

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return preprocess.flow_input_points(points, self.half_fov_deg, self.margin_deg)


def as_given(points: np.ndarray) -> np.ndarray:
    """A preparation for frames whose ``points`` are already the tracker's points."""
    return points


class OnlineLoop:
    """One sequence tracked online, one :meth:`step` per frame.

    Args:
        tracker: a fresh tracker (``update(detections, points=, flow=, frame_gap=)``).
        flow_source: where scene flow comes from; ``None`` runs the tracker on boxes
            only (AB3DMOT; FlowMOT then predicts by its constant-velocity fallback).
        sequence: name used as the flow cache's sequence key.
        prepare: the frame's raw scan -> the tracker's points (default
            :class:`FieldOfView`); only called when there is a flow source.
        keep_every: frame step assumed before the first frame (the frame gap told there).
        stats: seconds spent preparing clouds are added here.
        query_margin: when the tracker's registry entry has ``reads_flow_in_boxes`` (its
            ``flow_boxes()`` names the boxes it reads flow in) and the source answers
            queries, flow is asked only for the previous points inside those boxes grown
            by this many metres (``TrackStep.flow`` is NaN elsewhere); ``None`` always
            asks for the whole cloud, and so does a tracker built outside
            ``flowmot.track.TRACKERS`` (the registry cannot vouch for it).
    """

    def __init__(self, tracker: Any, flow_source: FlowSource | None = None, *,
                 sequence: str = "live",
                 prepare: Callable[[np.ndarray], np.ndarray] | None = None,
                 keep_every: int = 1, stats: LoopStats | None = None,
                 query_margin: float | None = QUERY_MARGIN_M) -> None:
        self.tracker, self.flow_source, self.sequence = tracker, flow_source, sequence
        self.query_margin = query_margin
        self.prepare = prepare if prepare is not None else FieldOfView()
        self.keep_every = keep_every
        self.stats = stats if stats is not None else LoopStats()
        self._prev: tuple[Frame, np.ndarray | None] | None = None
        entry = TRACKERS.entry_of(tracker)  # a tracker built outside the registry: None
        self._reads_flow_in_boxes = entry is not None and entry.reads_flow_in_boxes

    def step(self, frame: Frame) -> TrackStep:
        """Track one frame (the next kept frame of the sequence)."""
        points = flow = None
        if self.flow_source is not None and frame.points is not None:
            start = time.perf_counter()
            points = self.prepare(frame.points)
            self.stats.preprocess_s += time.perf_counter() - start
        prev = self._prev
        if prev is not None and prev[1] is not None and points is not None \
                and len(prev[1]) and len(points):
            query = self._query(prev[1])
            if query is None:
                flow = self.flow_source.flow(self.sequence, prev[0], prev[1], frame, points)
            else:
                flow = self.flow_source.flow(self.sequence, prev[0], prev[1], frame, points,
                                             query=query)
        gap = frame.index - prev[0].index if prev is not None else self.keep_every
        tracklets = self.tracker.update(frame.detections, points=points, flow=flow, frame_gap=gap)
        self._prev = (frame, points)
        return TrackStep(frame.index, tracklets, points, flow,
                         int((~frame.detections.valid_mask()).sum()),
                         self.flow_source is not None and frame.points is None)


    def _query(self, prev_points: np.ndarray) -> np.ndarray | None:
        """Mask of the previous points near the boxes the tracker reads, or ``None``."""
        if self.query_margin is None or not self._reads_flow_in_boxes \
                or not getattr(self.flow_source, "answers_queries", False):
            return None
        from flowmot.boxes import box_point_pairs

        grown = np.array(self.tracker.flow_boxes(), dtype=np.float64).reshape(-1, 7)
        grown[:, 3:6] += 2.0 * self.query_margin  # about the centre: grown on every face
        mask = np.zeros(len(prev_points), bool)
        if len(grown):
            mask[box_point_pairs(prev_points, grown)[1]] = True
        return mask


def track_sequence(
    frames: Iterable[Frame],
    tracker: Any,
    flow_source: FlowSource | None = None,
    *,
    sequence: str = "live",
    half_fov_deg: float = preprocess.KITTI_HALF_FOV_DEG,
    fov_margin_deg: float = preprocess.DEFAULT_FOV_MARGIN_DEG,
    keep_every: int = 1,
    stats: LoopStats | None = None,
) -> Iterator[TrackStep]:
    """Track one sequence online, yielding each frame's tracklets as soon as it is tracked.

    :class:`OnlineLoop` over ``frames`` (consumed lazily, so a live source works), with
    the clouds cut to the camera field of view ``half_fov_deg`` + ``fov_margin_deg``;
    seconds spent getting frames from ``frames`` add to ``stats.read_s``.

    Yields:
        One :class:`TrackStep` per frame.
    """
    loop = OnlineLoop(tracker, flow_source, sequence=sequence,
                      prepare=FieldOfView(half_fov_deg, fov_margin_deg),
                      keep_every=keep_every, stats=stats)
    iterator = iter(frames)
    while True:
        start = time.perf_counter()
        frame = next(iterator, None)
        loop.stats.read_s += time.perf_counter() - start
        if frame is None:
            return
        yield loop.step(frame)


# --- frame sources ----------------------------------------------------------------------


def env_frames(env: Any, detect: Any, n_frames: int, *, seed: int | None = None,
               category: str = "Car", action: Any = 1) -> Iterator[Frame]:
    """Frames of a live LiDAR env (an ``envs`` scenario env, e.g. ``envs.make_lidar_env``).

    Resets ``env`` (with ``seed``), then steps it with ``action`` (1: highway-env's IDLE,
    which the autopilot ego ignores) and yields each frame as soon as it is simulated;
    nothing is written. Each frame's scan and labels come from the env's accessor
    ``env.unwrapped.labels()`` (``lidar`` points in the LiDAR frame, ``boxes``,
    ``track_ids``, ``categories``), merged with ``info`` (``ego_pose``, world from LiDAR).

    Args:
        detect: ``detect(frame) -> FrameDetections``, the detector run on each frame's
            labels-and-info mapping (e.g. ``flowmot.detector.make_detector`` wrapped to
            return the category's boxes); its result is filtered to ``category``.
        n_frames: frames to yield (the first comes from ``reset``).
    """
    _, info = env.reset(seed=seed)
    for index in range(n_frames):
        if index:
            _, _, _, _, info = env.step(action)
        info = {**env.unwrapped.labels(flow=False), **info}
        detections = detect(info)
        keep = np.flatnonzero([c == category for c in detections.categories])
        truth = np.flatnonzero([c == category for c in info["categories"]])
        yield Frame(index, detections.select(keep), np.asarray(info["lidar"]["points"]),
                    np.asarray(info["boxes"])[truth], np.asarray(info["track_ids"])[truth],
                    np.asarray(info["ego_pose"]))


def kitti_frames(reader: kitti.KittiSequence, frame_ids: Iterable[int], category: str, *,
                 with_points: bool = True, with_labels: bool = False,
                 allow_missing_lidar: bool = True) -> Iterator[Frame]:
    """Frames of a KITTI-layout sequence (real or simulated), read lazily one at a time.

    Args:
        reader: the sequence (``load_points=False``: scans are read here, if wanted).
        frame_ids: the kept frame ids.
        category: the detections' class kept.
        with_points: read each velodyne scan (``Frame.points`` is ``None`` where the
            file is missing).
        with_labels: attach the ground-truth boxes, ids (DontCare and bad rows dropped)
            and the oxts pose, for the box oracle.
        allow_missing_lidar: a scan with 0 points, or the same bytes as the previous kept
            frame's, gives ``points=None``; ``False`` makes it an InputError instead.
    """
    last_points = None  # the previous kept frame's scan
    for index in frame_ids:
        frame = reader[index]
        dets = frame.detections.of_type(category)
        detections = FrameDetections.from_boxes(
            dets.boxes_lidar(reader.calib), dets.score, category, dets.bbox, dets.alpha)
        points = None
        if with_points:
            path = reader.velodyne_path(index)
            if path.is_file():
                # float32 as read: the loop's preparation crops first and converts the
                # points in view only (a whole-scan float64 copy: ~0.7 ms a scan)
                points = kitti.read_velodyne(path)[:, :3]
                repeated = last_points is not None and np.array_equal(points, last_points)
                last_points = points
                if len(points) == 0 or repeated:  # 0-byte, or a repeated scan
                    unusable_scan(path, "is empty (0 points)" if len(points) == 0 else
                                   "holds the same scan as the previous kept frame",
                                   allow_missing_lidar)
                    points = None
        gt_boxes = gt_ids = None
        if with_labels:
            gt_boxes, gt_ids = _label_boxes(frame, reader.calib)
        yield Frame(index, detections, points, gt_boxes, gt_ids, frame.pose_world_lidar)


def unusable_scan(path: Path, what: str, allow: bool) -> None:
    """A kept frame without a usable scan: an InputError unless ``allow``
    (``--allow-missing-lidar``)."""
    if not allow:
        raise InputError(f"{what}; FlowMOT would predict this frame from the fallback only "
                         "(pass --allow-missing-lidar to go on)", path)


def _label_boxes(frame: Any, calib: Any) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth boxes (LiDAR) and track ids of a frame, DontCare and bad rows dropped."""
    labels = frame.labels.without_dontcare()
    boxes = labels.boxes_lidar(calib)
    ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 3:6] > 0).all(axis=1)
    return boxes[ok], labels.track_id[ok]


