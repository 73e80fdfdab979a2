"""The tracking pipeline as a library: frames in, per-frame tracklets out, online.

:func:`track_sequence` is the whole online loop — preprocess each cloud, get the scene
flow of the previous kept cloud into this one from a *flow source*, step the tracker —
over :class:`Frame` objects from any source: a KITTI-layout root (:func:`kitti_frames`),
a simulated root (the same reader), or the live env (``examples/live_env.py``). It
yields one :class:`TrackStep` per frame as soon as the frame is tracked and writes
nothing. :func:`track_root` is ``flowmot track`` without the argument parsing: it runs
:func:`track_sequence` over a root's split and writes KITTI tracking rows and
``run.json``. See docs/architecture.md ("Data flow").
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from flowmot import kitti, preprocess
from flowmot.cache import FlowCache
from flowmot.errors import InputError
from flowmot.io import atomic_write_json, check_output_dir, make_output_dir, remove_empty_dirs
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
    """What :func:`track_sequence` yields per frame.

    Attributes:
        index: the frame's id.
        tracklets: the tracker's output for the frame (LiDAR frame).
        points: the flow-input points of the frame (non-ground, expanded field of view),
            or ``None`` when the tracker takes no flow or the scan is missing.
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
class PipelineStats:
    """Seconds spent outside the tracker, summed over every frame given to the pipeline."""

    read_s: float = 0.0  # getting frames from their source (file reads, conversions)
    preprocess_s: float = 0.0  # field-of-view crop and ground labelling (preprocess.ground_mask)


class FlowSource(Protocol):
    """Scene flow of the previous kept frame's points into the current frame."""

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

    def flow(self, sequence: str, prev: Frame, prev_points: np.ndarray, frame: Frame,
             points: np.ndarray) -> np.ndarray:
        return self.cache.flow(self.estimator, sequence, prev.index, frame.index, prev_points,
                               points)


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


@dataclass(frozen=True)
class TrackConfig:
    """Everything that shapes a tracking run's results (``flowmot track``'s flags).

    Attributes:
        tracker: a registered tracker (``flowmot.track.TRACKERS``).
        flow: a registered flow estimator for trackers with ``uses_flow``; ignored
            (recorded as ``None``) for the others.
        category: KITTI class tracked.
        hz: frame rate to track at (a 10 Hz sequence keeps every ``10/hz``-th frame).
        drop_frames: frame ids removed from every sequence after down-sampling.
        fov_margin_deg: degrees added to each side of the camera field of view.
        checkpoint, device: FlowNet3D's checkpoint (None: the shipped one) and torch device.
    """

    tracker: str = "flowmot"
    flow: str | None = "flownet3d"
    category: str = "Car"
    hz: float = 10.0
    drop_frames: tuple[int, ...] = ()
    fov_margin_deg: float = preprocess.DEFAULT_FOV_MARGIN_DEG
    checkpoint: Path | None = None
    device: str = "cpu"

    @property
    def uses_flow(self) -> bool:
        """Whether the tracker takes scene flow (its registry capability)."""
        return bool(TRACKERS.entry(self.tracker).uses_flow)

    @property
    def keep_every(self) -> int:
        """Source frames per kept frame at a 10 Hz base rate."""
        return kitti.keep_every_for_hz(self.hz)

    @property
    def flow_name(self) -> str | None:
        """The flow estimator actually used (``None`` for trackers without flow)."""
        return self.flow if self.uses_flow else None


def track_sequence(
    frames: Iterable[Frame],
    tracker: Any,
    flow_source: FlowSource | None = None,
    *,
    sequence: str = "live",
    half_fov_deg: float = preprocess.KITTI_HALF_FOV_DEG,
    fov_margin_deg: float = preprocess.DEFAULT_FOV_MARGIN_DEG,
    keep_every: int = 1,
    stats: PipelineStats | None = None,
) -> Iterator[TrackStep]:
    """Track one sequence online, yielding each frame's tracklets as soon as it is tracked.

    Args:
        frames: the sequence's kept frames in order (any iterable; it is consumed lazily,
            so a live source works).
        tracker: a fresh tracker (``update(detections, points=, flow=, frame_gap=)``).
        flow_source: where scene flow comes from; ``None`` runs the tracker on boxes
            only (AB3DMOT; FlowMOT then predicts by its constant-velocity fallback).
        sequence: name used as the flow cache's sequence key.
        half_fov_deg, fov_margin_deg: camera field of view the flow points are cut to.
        keep_every: frame step assumed before the first frame (the frame gap told there).
        stats: seconds spent reading and preprocessing are added here.

    Yields:
        One :class:`TrackStep` per frame.
    """
    stats = stats if stats is not None else PipelineStats()
    iterator = iter(frames)
    prev: tuple[Frame, np.ndarray | None] | None = None
    while True:
        start = time.perf_counter()
        frame = next(iterator, None)
        stats.read_s += time.perf_counter() - start
        if frame is None:
            return
        points = flow = None
        if flow_source is not None and frame.points is not None:
            start = time.perf_counter()
            points = preprocess.flow_input_points(frame.points, half_fov_deg, fov_margin_deg)
            stats.preprocess_s += time.perf_counter() - start
        if prev is not None and prev[1] is not None and points is not None \
                and len(prev[1]) and len(points):
            flow = flow_source.flow(sequence, prev[0], prev[1], frame, points)
        gap = frame.index - prev[0].index if prev is not None else keep_every
        tracklets = tracker.update(frame.detections, points=points, flow=flow, frame_gap=gap)
        yield TrackStep(frame.index, tracklets, points, flow,
                        int((~frame.detections.valid_mask()).sum()),
                        flow_source is not None and frame.points is None)
        prev = (frame, points)


# --- frame sources -----------------------------------------------------------------------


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
                points = kitti.read_velodyne(path)[:, :3].astype(np.float64)
                repeated = last_points is not None and np.array_equal(points, last_points)
                last_points = points
                if len(points) == 0 or repeated:  # 0-byte, or a repeated scan
                    _unusable_scan(path, "is empty (0 points)" if len(points) == 0 else
                                   "holds the same scan as the previous kept frame",
                                   allow_missing_lidar)
                    points = None
        gt_boxes = gt_ids = None
        if with_labels:
            gt_boxes, gt_ids = _label_boxes(frame, reader.calib)
        yield Frame(index, detections, points, gt_boxes, gt_ids, frame.pose_world_lidar)


def _unusable_scan(path: Path, what: str, allow: bool) -> None:
    """A kept frame without a usable scan: an error unless ``allow`` (--allow-missing-lidar)."""
    if not allow:
        raise InputError(f"{what}; FlowMOT would predict this frame from the fallback only "
                         "(pass --allow-missing-lidar to go on)", path)


def _check_scans(readers: list, kept: dict, allow: bool) -> None:
    """Before any work: every kept frame of a flow-using tracker has a non-empty ``.bin``."""
    for reader in readers:
        if not reader.velodyne_dir.is_dir():
            if not allow:
                raise InputError("velodyne folder not found: FlowMOT has no scans to compute "
                                 "flow from (pass --allow-missing-lidar to go on with the "
                                 "fallback only)", reader.velodyne_dir)
            continue
        for frame in kept[reader.sequence].tolist():
            path = reader.velodyne_path(frame)
            if not path.is_file():
                _unusable_scan(path, "velodyne file not found", allow)
            elif path.stat().st_size == 0:
                _unusable_scan(path, "is empty (0 bytes)", allow)


def _label_boxes(frame: Any, calib: Any) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth boxes (LiDAR) and track ids of a frame, DontCare and bad rows dropped."""
    labels = frame.labels.without_dontcare()
    boxes = labels.boxes_lidar(calib)
    ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 3:6] > 0).all(axis=1)
    return boxes[ok], labels.track_id[ok]


def tracklets_to_rows(tracklets: FrameTracklets, frame_index: int,
                      calib: Any) -> kitti.TrackingRows:
    """Tracklets of one frame -> KITTI tracking rows (2D box and alpha from the detection;
    the projected box and the box's own alpha where the detection had none)."""
    dims, location, rotation_y, alpha_box = kitti.lidar_boxes_to_camera(
        tracklets.boxes_lidar, calib)
    bbox = tracklets.bbox_2d.copy()
    unknown = (bbox == -1).all(axis=1)  # no 2D box in the detections: use the projection
    if unknown.any():
        bbox[unknown] = kitti.image_boxes(tracklets.boxes_lidar[unknown], calib)[0]
    alpha = np.where(tracklets.alpha == -10, alpha_box, tracklets.alpha)
    n = len(tracklets)
    return kitti.TrackingRows(
        frame=np.full(n, frame_index), track_id=tracklets.track_ids, type=tracklets.categories,
        truncated=np.zeros(n), occluded=np.zeros(n), alpha=alpha, bbox=bbox, dims_hwl=dims,
        location=location, rotation_y=rotation_y, score=tracklets.scores,
    )


def detection_names(root: Path, category: str, split: str, sequences: list[str]) -> dict[str, str]:
    """Detection folder of each sequence when none is named.

    The one folder under ``ROOT/detection`` named ``*_<category>_<split>``
    serves every sequence. Without one (e.g. ``--split all`` on a simulated
    root, whose detections sit in ``*_Car_train`` and ``*_Car_val``), each
    sequence takes the one ``*_<category>_*`` folder holding its file.

    Raises:
        InputError: none or several folders fit (the message lists what exists).
    """
    folder = root / "detection"
    present = sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []
    listing = f"present: {', '.join(present) or 'none'}"
    matching = [name for name in present if name.endswith(f"_{category}_{split}")]
    if len(matching) == 1:
        return {seq: matching[0] for seq in sequences}
    if len(matching) > 1:
        raise InputError(f"several detection folders named *_{category}_{split}; pass "
                         f"--detections NAME ({listing})", folder)
    of_category = [name for name in present if f"_{category}_" in name]
    names = {}
    for seq in sequences:
        holding = [name for name in of_category if (folder / name / f"{seq}.txt").is_file()]
        if len(holding) != 1:
            what = "no detection folder" if not holding else "several detection folders"
            raise InputError(f"{what} named *_{category}_{split} (or *_{category}_* holding "
                             f"{seq}.txt); pass --detections NAME ({listing})", folder)
        names[seq] = holding[0]
    return names


@dataclass
class RootRun:
    """What :func:`track_root` did: the ``run.json`` record and the per-sequence rows."""

    record: dict
    rows: dict[str, kitti.TrackingRows] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.record["timing"]["frames"])


def track_root(root: Path, out: Path, config: TrackConfig, *, split: str = "val",
               detections: str | None = None, cache: Path | None = None,
               use_cache: bool = True, progress: bool = True,
               allow_missing_lidar: bool = False) -> RootRun:
    """``flowmot track`` as a function: track a root's split, write ``out/data`` + ``run.json``.

    Per sequence of the split it reads the kept frames (:func:`kitti_frames`), runs
    :func:`track_sequence` with a fresh registered tracker and the configured flow
    source, and writes every output tracklet with its score in KITTI tracking format
    (18 columns) to ``out/data/SSSS.txt`` (the folder is replaced only when all
    sequences are done), plus ``out/run.json`` (configuration, kept frames per
    sequence, tracker-only timing with flow time apart). See ``docs/tracking.md``.

    Args:
        detections: detection folder under ``ROOT/detection`` (default: see
            :func:`detection_names`).
        cache: scene-flow cache folder (default ``ROOT/cache/scene_flow``).
        use_cache: ``False`` neither reads nor writes the cache.
        allow_missing_lidar: go on when a flow-using tracker's kept frame has no usable
            scan (missing, 0 bytes or points, or repeated); those frames use the fallback.

    Raises:
        InputError: a missing root, an unknown category/tracker/estimator, no fitting
            detection folder, labels missing for the box oracle.
    """
    from tqdm import tqdm

    root = Path(root)
    if not root.is_dir():
        raise InputError("data root not found", root)
    if config.category not in kitti.TYPE_IDS:
        raise InputError(f"--category must be one of {sorted(kitti.TYPE_IDS)}, got "
                         f"{config.category!r}")
    tracker_entry = TRACKERS.entry(config.tracker)
    out = Path(out)
    check_output_dir(out, "--out")
    if cache is not None and use_cache and Path(cache).exists() and not Path(cache).is_dir():
        raise InputError("--cache: exists and is a file, not a folder", cache)
    sequences = kitti.split_sequences(root, split)
    det_names = ({seq: detections for seq in sequences} if detections
                 else detection_names(root, config.category, split, sequences))
    keep_every = config.keep_every
    drop = sorted(set(config.drop_frames))
    flow_cache = FlowCache(None if not use_cache else (cache or root / "cache" / "scene_flow"))
    source = None
    flow_entry = None
    if tracker_entry.uses_flow:
        from flowmot.flow.estimators import ESTIMATORS

        flow_entry = ESTIMATORS.entry(config.flow)
        source = flow_source(config.flow, flow_cache, checkpoint=config.checkpoint,
                             device=config.device)

    readers = [kitti.KittiSequence(root, seq, detections=det_names[seq], load_points=False)
               for seq in sequences]
    kept = {r.sequence: kitti.downsample_frames(r.frame_ids, keep_every, drop) for r in readers}
    if flow_entry is not None and flow_entry.needs_labels \
            and any(r.labels is None for r in readers):
        missing = next(r for r in readers if r.labels is None)
        raise InputError(f"--flow {config.flow} needs ground-truth labels",
                         kitti.label_path(root, missing.sequence))
    if source is not None:
        _check_scans(readers, kept, allow_missing_lidar)

    out_created = make_output_dir(out, "--out")  # checked: writable, not a file, not full
    staging = Path(tempfile.mkdtemp(prefix=".data.tmp-", dir=out))
    record: dict = {"sequences": {}, "kept_frames": {}}
    stats = PipelineStats()
    frames_total, tracker_s = 0, 0.0
    tracker_config: dict = {}
    result = RootRun(record)
    bar = tqdm(total=sum(len(v) for v in kept.values()), desc=f"track {config.tracker}",
               unit="frame", disable=not progress)
    try:
        for reader in readers:
            seq = reader.sequence
            tracker = TRACKERS.create(config.tracker, keep_every=keep_every)
            frames = kitti_frames(reader, kept[seq].tolist(), config.category,
                                  with_points=source is not None,
                                  with_labels=flow_entry is not None and flow_entry.needs_labels,
                                  allow_missing_lidar=allow_missing_lidar)
            parts, missing_bins, invalid = [], [], 0
            for step in track_sequence(
                    frames, tracker, source, sequence=seq,
                    half_fov_deg=preprocess.camera_half_fov_deg(reader.calib),
                    fov_margin_deg=config.fov_margin_deg, keep_every=keep_every, stats=stats):
                invalid += step.invalid_detections
                if step.points_missing:
                    missing_bins.append(step.index)
                if len(step.tracklets):
                    parts.append(tracklets_to_rows(step.tracklets, step.index, reader.calib))
                bar.update(1)
            rows = kitti.TrackingRows.concat(parts) if parts else kitti.TrackingRows.empty(True)
            kitti.write_tracking(staging / f"{seq}.txt", rows)
            summary = {
                "frames_total": int(reader.n_frames), "frames_kept": len(kept[seq]),
                "rows": len(rows), "tracks": len(set(rows.track_id.tolist())),
                "invalid_detections_dropped": invalid, "missing_velodyne": missing_bins,
            }
            if hasattr(tracker, "flow_predictions"):
                summary["predictions_from_flow"] = tracker.flow_predictions
                summary["predictions_by_fallback"] = tracker.fallback_predictions
            tracker_config = tracker.config()
            frames_total += tracker.timing.frames
            tracker_s += tracker.timing.tracker_s
            record["kept_frames"][seq] = kept[seq].tolist()
            record["sequences"][seq] = summary
            result.rows[seq] = rows
        _publish(staging, out / "data")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        remove_empty_dirs(out_created)  # a failed run leaves no empty --out it made
        raise
    finally:
        bar.close()
        shutil.rmtree(staging, ignore_errors=True)

    record["config"] = {
        "data": str(root.resolve()), "split": split, "sequences": sequences,
        "category": config.category, "detections": sorted(set(det_names.values())),
        "hz": config.hz,
        "keep_every": keep_every, "drop_frames": drop,
        "tracker": tracker_config or {"tracker": config.tracker},
        "flow": config.flow_name,
        "flow_cache_key": None if source is None else source.cache_key,
        "checkpoint": None if config.checkpoint is None else str(config.checkpoint),
        "preprocess": {"half_fov_deg": "from calib P2", "fov_margin_deg": config.fov_margin_deg,
                       "ground": "ground_mask(patchwork)"},
        "cache": None if flow_cache.root is None else str(flow_cache.root), "git": _git_hash(),
    }
    frames = max(frames_total, 1)
    record["timing"] = {
        "frames": frames_total, "tracker_s": tracker_s,
        "tracker_fps": frames_total / tracker_s if tracker_s else None,
        "flow_s": flow_cache.stats.compute_s, "flow_pairs_computed": flow_cache.stats.misses,
        "flow_pairs_cached": flow_cache.stats.hits, "preprocess_s": stats.preprocess_s,
        "read_s": stats.read_s, "tracker_ms_per_frame": 1e3 * tracker_s / frames,
    }
    atomic_write_json(out / "run.json", record)
    return result


def _git_hash() -> str | None:
    try:
        done = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None


def _publish(staging: Path, target: Path) -> None:
    """Move the finished results folder into place, replacing an older one."""
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{time.time_ns()}")
        target.rename(old)
    staging.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
