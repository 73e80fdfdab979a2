"""What ``flowmot view`` shows of one sequence, frame by frame, as plain arrays (no Rerun).

:func:`open_scene` checks the input before anything is recorded — the sequence is in the
root, every results folder holds it and no sequence the root lacks, the frame range lies
inside the sequence — and :func:`scene_frames` then yields one :class:`ViewFrame` per
frame: the scan, FlowMOT's flow arrows, the ground-truth boxes, the detections and each
results folder's tracklets, all in the frame's LiDAR frame, plus its world-from-LiDAR
pose. Files are read with :mod:`flowmot.kitti`'s readers and flow comes from
:class:`flowmot.cache.FlowCache`, so the viewer sees exactly what ``flowmot track`` read
and wrote. The Rerun side is :mod:`flowmot.view.record`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flowmot import kitti, preprocess
from flowmot.cache import FlowCache, cloud_digest
from flowmot.errors import FlowMOTWarning, InputError

#: Scan colourings (``--colour``).
COLOUR_MODES = ("height", "intensity", "ground", "flow")


@dataclass(frozen=True)
class ViewOptions:
    """What to record and how much of it (the downsampling knobs of ``flowmot view``).

    Attributes:
        colour: scan colouring, one of :data:`COLOUR_MODES`.
        max_points: keep at most this many scan points a frame (a seeded random subset);
            ``None`` keeps every point.
        max_arrows: flow arrows drawn a frame (a seeded random subset of the flow points).
        every: record every ``every``-th frame of the range.
        trail: past centres kept in each tracklet's trail [frames].
    """

    colour: str = "height"
    max_points: int | None = None
    max_arrows: int = 1500
    every: int = 1
    trail: int = 20


@dataclass(frozen=True)
class BoxSet:
    """Boxes of one frame, LiDAR frame (``[x, y, z, l, w, h, yaw]``, centre).

    Attributes:
        boxes_lidar: ``(N, 7)``.
        ids: ``(N,)`` track ids (-1 for detections).
        types: N category names.
        scores: ``(N,)`` confidences, or ``None`` (labels).
    """

    boxes_lidar: np.ndarray
    ids: np.ndarray
    types: list[str]
    scores: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.types)

    @classmethod
    def from_rows(cls, rows: kitti.TrackingRows, calib: kitti.Calib) -> BoxSet:
        """Tracking rows (labels or results, camera frame) without DontCare rows."""
        rows = rows.without_dontcare()
        return cls(rows.boxes_lidar(calib), rows.track_id.copy(), list(rows.type),
                   None if rows.score is None else rows.score.copy())


@dataclass(frozen=True)
class ViewFrame:
    """Everything recorded for one frame (LiDAR frame unless named otherwise).

    Attributes:
        index: the frame id (the recording's ``frame`` timeline).
        points_lidar: ``(N, 3)`` scan points.
        point_values: ``(N,)`` the value the scan is coloured by (metres of height,
            reflectance, 1 for ground, flow magnitude in metres; NaN: no value).
        flow_origins_lidar: ``(K, 3)`` points of the previous flow frame (in its LiDAR
            frame, as FlowMOT uses them) and ``flow_vectors`` ``(K, 3)`` their flow into
            this frame; both ``None`` without flow.
        truth: ground-truth boxes, or ``None`` (no labels).
        detections: the detections, or ``None`` (no detection folder).
        tracks: results folder name -> its tracklets.
        pose_world_lidar: ``(4, 4)`` world from LiDAR (identity without poses).
    """

    index: int
    points_lidar: np.ndarray
    point_values: np.ndarray
    flow_origins_lidar: np.ndarray | None
    flow_vectors: np.ndarray | None
    truth: BoxSet | None
    detections: BoxSet | None
    tracks: dict[str, BoxSet] = field(default_factory=dict)
    pose_world_lidar: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass
class ResultsFolder:
    """One ``flowmot track`` output: ``RESULTS/data/SSSS.txt`` and ``RESULTS/run.json``."""

    name: str
    path: Path
    rows: kitti.TrackingRows
    record: dict


@dataclass
class Scene:
    """The checked input of one recording (built by :func:`open_scene`)."""

    reader: kitti.KittiSequence
    frames: list[int]
    results: list[ResultsFolder]
    flow: FlowPairs | None
    options: ViewOptions


def parse_frame_range(text: str | None, n_frames: int, sequence: str) -> tuple[int, int]:
    """``--frames A:B`` -> ``(A, B)``, frames ``A .. B-1`` (Python's slice; ``A:`` and
    ``:B`` leave an end open; a single ``A`` is that frame).

    Raises:
        InputError: not ``A:B`` with integers, an empty range, or outside ``0..n-1``.
    """
    if text is None:
        return 0, n_frames
    valid = f"sequence {sequence} has frames 0..{n_frames - 1}"
    parts = text.split(":") if ":" in text else [text, str(int(text) + 1) if
                                                  text.strip().isdigit() else ""]
    try:
        start = int(parts[0]) if parts[0].strip() else 0
        stop = int(parts[1]) if parts[1].strip() else n_frames
        if len(parts) != 2:
            raise ValueError
    except ValueError:
        raise InputError(f"--frames: expected A:B (frames A..B-1), got {text!r}") from None
    if not 0 <= start < stop <= n_frames:
        raise InputError(f"--frames {text}: outside the sequence or empty ({valid})")
    return start, stop


def read_results_folder(path: Path, root_sequences: list[str], sequence: str,
                        n_frames: int) -> ResultsFolder:
    """Read one results folder's rows of ``sequence`` (and its ``run.json``, if any).

    Raises:
        InputError: no ``data/`` folder, results for sequences the root lacks, no file
            for ``sequence``, or rows on frames outside the sequence.
    """
    path = Path(path)
    data = path / "data"
    if not data.is_dir():
        raise InputError("--results: no data/ folder (not a flowmot track results folder)",
                         path)
    held = sorted(p.stem for p in data.glob("*.txt"))
    foreign = [seq for seq in held if seq not in root_sequences]
    if foreign:
        raise InputError(f"--results holds sequence {foreign[0]} that the root lacks "
                         f"({len(foreign)} such; the root has {', '.join(root_sequences)}): "
                         "results of another root?", data / f"{foreign[0]}.txt")
    file = kitti.results_path(path, sequence)
    if not file.is_file():
        raise InputError(f"--results has no file for sequence {sequence}", file)
    rows = kitti.read_tracking(file)
    outside = np.flatnonzero((rows.frame < 0) | (rows.frame >= n_frames))
    if len(outside):
        raise InputError(f"frame {int(rows.frame[outside[0]])} is outside sequence {sequence} "
                         f"(frames 0..{n_frames - 1}); {len(outside)} rows are outside", file)
    run_json = path / "run.json"
    record = json.loads(run_json.read_text()) if run_json.is_file() else {}
    return ResultsFolder(path.name or str(path), path, rows, record)


def _warn_other_root(folder: ResultsFolder, root: Path) -> None:
    """A run.json naming another data root: a warning (roots get moved), not an error."""
    tracked = folder.record.get("config", {}).get("data")
    if tracked and Path(tracked).resolve() != Path(root).resolve():
        warnings.warn(f"--results {folder.path}: run.json says it tracked {tracked}, not "
                      f"{root}", FlowMOTWarning, stacklevel=3)


def open_scene(root: Path, results: list[Path], *, sequence: str | None = None,
               frames: str | None = None, detections: str | None = None,
               flow: str | None = "auto", options: ViewOptions | None = None) -> Scene:
    """Check the input of one recording and open its readers.

    Args:
        root: a KITTI-layout root (simulated or real).
        results: ``flowmot track`` output folders to show.
        sequence: the sequence (default: the root's first that every results folder
            holds).
        frames: ``A:B`` (see :func:`parse_frame_range`).
        detections: detection folder under ``ROOT/detection`` (default: the one a
            results folder's ``run.json`` names, else the one folder holding the sequence).
        flow: ``auto`` (the cache of the first results folder that used flow, else none),
            ``cache`` (that cache, an error if none), ``none``, or a registered flow
            estimator (computed through the root's flow cache).
        options: downsampling and colouring.

    Raises:
        InputError: see :func:`read_results_folder` and :func:`parse_frame_range`; a
            missing root or sequence; an unknown colour, flow or detection folder.
    """
    options = options or ViewOptions()
    root = Path(root)
    if not root.is_dir():
        raise InputError("--data: data root not found", root)
    if options.colour not in COLOUR_MODES:
        raise InputError(f"--colour must be one of {', '.join(COLOUR_MODES)}, got "
                         f"{options.colour!r}")
    present = kitti.present_sequences(root)
    if not present:
        raise InputError("--data: no sequences (no training/velodyne/SSSS nor "
                         "training/label_02/SSSS.txt)", root)
    sequence = kitti.normalise_sequence(sequence) if sequence is not None \
        else _first_shown(present, results)
    if sequence not in present:
        raise InputError(f"--sequence {sequence}: not in the root (it has "
                         f"{', '.join(present)})", root)
    probe = kitti.KittiSequence(root, sequence, load_points=False)
    folders = [read_results_folder(p, present, sequence, probe.n_frames) for p in results]
    for folder in folders:
        _warn_other_root(folder, root)
    names = [f.name for f in folders]
    if len(set(names)) != len(names):
        raise InputError(f"--results: two folders named {names} (the recording names "
                         "entities by folder name)")
    reader = kitti.KittiSequence(root, sequence, load_points=False,
                                 detections=_detection_name(root, sequence, detections,
                                                            folders))
    start, stop = parse_frame_range(frames, reader.n_frames, sequence)
    frame_ids = list(range(start, stop, options.every))
    return Scene(reader, frame_ids, folders, _flow_pairs(flow, reader, folders, frame_ids),
                 options)


def _first_shown(present: list[str], results: list[Path]) -> str:
    """The default sequence: the root's first that every results folder holds (a val-split
    run lacks the train sequences), else the root's first."""
    held = [s for s in present
            if all(kitti.results_path(folder, s).is_file() for folder in results)]
    return (held or present)[0]


def _detection_name(root: Path, sequence: str, name: str | None,
                    folders: list[ResultsFolder]) -> str | None:
    """The detection folder to show: given, named by a run.json, or the only one holding
    the sequence's file; ``None`` when there is none to show."""
    if name is not None:
        if not kitti.detection_path(root, name, sequence).is_file():
            raise InputError(f"--detections {name}: no file for sequence {sequence}",
                             kitti.detection_path(root, name, sequence))
        return name
    for folder in folders:
        named = folder.record.get("resolved", {}).get("detections") or []
        holding = [n for n in named if kitti.detection_path(root, n, sequence).is_file()]
        if len(holding) == 1:
            return holding[0]
    base = root / "detection"
    holding = sorted(p.name for p in base.glob("*") if (p / f"{sequence}.txt").is_file()) \
        if base.is_dir() else []
    return holding[0] if len(holding) == 1 else None


class FlowPairs:
    """FlowMOT's flow between consecutive flow frames, with the points it is defined on.

    The points are :func:`flowmot.preprocess.flow_input_points` of each scan (the clouds
    the tracker and the flow cache see); the flow comes from a :class:`FlowCache`, read
    only (``estimator=None``) or filled by ``estimator``. The last few frames' points and
    pairs are kept, so each is computed once.

    Args:
        reader: the sequence.
        frame_ids: frames with flow (the results' kept frames; pairs are consecutive ones).
        cache: the flow cache; ``cache_key``: its entry name (the estimator's key).
        estimator: computes a missing pair, or ``None`` (a missing pair has no arrows).
        fov_margin_deg: the field-of-view margin the points were cut with.
    """

    def __init__(self, reader: kitti.KittiSequence, frame_ids: list[int], cache: FlowCache,
                 cache_key: str, estimator: object | None = None,
                 fov_margin_deg: float = preprocess.DEFAULT_FOV_MARGIN_DEG) -> None:
        self.reader, self.cache, self.cache_key = reader, cache, cache_key
        self.estimator = estimator
        self.frame_ids = sorted(frame_ids)
        self.half_fov_deg = preprocess.camera_half_fov_deg(reader.calib)
        self.fov_margin_deg = fov_margin_deg
        self._points: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._flows: dict[tuple[int, int], np.ndarray | None] = {}

    def neighbours(self, frame: int) -> tuple[int | None, int | None]:
        """The flow frames before and after ``frame`` (``None`` at an end)."""
        at = int(np.searchsorted(self.frame_ids, frame))
        before = self.frame_ids[at - 1] if at > 0 else None
        after_at = at + 1 if at < len(self.frame_ids) and self.frame_ids[at] == frame else at
        after = self.frame_ids[after_at] if after_at < len(self.frame_ids) else None
        return before, after

    def points(self, frame: int, scan: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """``(index, xyz)``: the flow-input points of ``frame`` and their rows in its scan
        (``scan``: the frame's scan if already read)."""
        if frame not in self._points:
            if scan is None:
                scan = kitti.read_velodyne(self.reader.velodyne_path(frame))
            scan = scan[:, :3]
            self._points[frame] = flow_input_index(scan.astype(np.float64),
                                                   self.half_fov_deg, self.fov_margin_deg)
            for old in sorted(self._points)[:-3]:
                del self._points[old]
        return self._points[frame]

    def flow(self, frame_a: int, frame_b: int) -> np.ndarray | None:
        """Flow of frame a's flow points into frame b, or ``None`` (not cached, no estimator)."""
        key = (frame_a, frame_b)
        if key not in self._flows:
            pc1, pc2 = self.points(frame_a)[1], self.points(frame_b)[1]
            if not len(pc1) or not len(pc2):
                result = None
            elif self.estimator is not None:
                result = self.cache.flow(self.estimator, self.reader.sequence, frame_a,
                                         frame_b, pc1, pc2)
            else:
                result = self.cache.load(self.cache_key, self.reader.sequence, frame_a,
                                         frame_b, cloud_digest(pc1, pc2), len(pc1))
            self._flows[key] = result
            for old in sorted(self._flows)[:-3]:
                del self._flows[old]
        return self._flows[key]


def flow_input_index(xyz: np.ndarray, half_fov_deg: float, margin_deg: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`flowmot.preprocess.flow_input_points` with the rows it keeps: ``(index, xyz)``.

    The same two steps (expanded field of view, then Patchwork++'s ground label on the
    crop), so the points and their cache digest match the tracker's.
    """
    inside = np.flatnonzero(preprocess.expanded_fov_mask(xyz, half_fov_deg, margin_deg))
    keep = inside[~preprocess.ground_mask(xyz[inside])]
    return keep, xyz[keep]


def _flow_pairs(flow: str | None, reader: kitti.KittiSequence, folders: list[ResultsFolder],
                frame_ids: list[int]) -> FlowPairs | None:
    """The flow source named by ``--flow`` (see :func:`open_scene`)."""
    if flow in (None, "none"):
        return None
    used = next((f for f in folders if f.record.get("resolved", {}).get("flow_cache_key")),
                None)
    if flow in ("auto", "cache"):
        if used is None:
            if flow == "auto":
                return None
            raise InputError("--flow cache: no --results folder's run.json names a flow "
                             "cache key (pass --flow ESTIMATOR to compute the flow)")
        config = used.record["resolved"]  # the cache folder, key and margin the run used
        kept = used.record.get("kept_frames", {}).get(reader.sequence, frame_ids)
        cache_root = config.get("cache") or reader.root / "cache" / "scene_flow"
        margin = config.get("preprocess", {}).get("fov_margin_deg",
                                                  preprocess.DEFAULT_FOV_MARGIN_DEG)
        return FlowPairs(reader, [f for f in kept if 0 <= f < reader.n_frames],
                         FlowCache(cache_root), config["flow_cache_key"],
                         fov_margin_deg=float(margin))
    from flowmot.flow.estimators import ESTIMATORS, make_estimator, tracking_flows

    if flow not in tracking_flows() or ESTIMATORS.entry(flow).per_pair:
        usable = [n for n in tracking_flows() if not ESTIMATORS.entry(n).per_pair]
        raise InputError(f"--flow must be auto, cache, none or one of {', '.join(usable)}, "
                         f"got {flow!r}")
    estimator = make_estimator(flow)
    return FlowPairs(reader, frame_ids, FlowCache(reader.root / "cache" / "scene_flow"),
                     estimator.cache_key, estimator)


def scene_frames(scene: Scene) -> Iterator[ViewFrame]:
    """One :class:`ViewFrame` per recorded frame, read lazily in order."""
    reader, options = scene.reader, scene.options
    for frame_id in scene.frames:
        frame = reader[frame_id]  # the reader visits every frame: position = id
        scan = kitti.read_velodyne(reader.velodyne_path(frame_id)) \
            if reader.velodyne_path(frame_id).is_file() else np.zeros((0, 4), np.float32)
        if scene.flow is not None and frame_id in scene.flow.frame_ids and len(scan):
            scene.flow.points(frame_id, scan)  # read once: kept for this and the next pair
        values = _point_values(scan, frame_id, scene.flow, options.colour)
        keep = _subset(len(scan), options.max_points, frame_id)
        origins = vectors = None
        if scene.flow is not None:
            before = scene.flow.neighbours(frame_id)[0]
            if before is not None and frame_id in scene.flow.frame_ids:
                vectors = scene.flow.flow(before, frame_id)
                if vectors is not None:
                    origins = scene.flow.points(before)[1]
                    pick = _subset(len(origins), options.max_arrows, frame_id)
                    origins, vectors = origins[pick], vectors[pick]
        yield ViewFrame(
            index=frame_id, points_lidar=scan[keep, :3], point_values=values[keep],
            flow_origins_lidar=origins, flow_vectors=vectors,
            truth=None if frame.labels is None else BoxSet.from_rows(frame.labels,
                                                                      reader.calib),
            detections=None if frame.detections is None else _detection_boxes(
                frame.detections, reader.calib),
            tracks={f.name: BoxSet.from_rows(f.rows.at_frame(frame_id), reader.calib)
                    for f in scene.results},
            pose_world_lidar=np.eye(4) if frame.pose_world_lidar is None
            else frame.pose_world_lidar,
        )


def _detection_boxes(dets: kitti.Detections, calib: kitti.Calib) -> BoxSet:
    return BoxSet(dets.boxes_lidar(calib), np.full(len(dets), -1, np.int64), list(dets.type),
                  np.asarray(dets.score, np.float64))


def _subset(n: int, limit: int | None, seed: int) -> np.ndarray:
    """Sorted rows of a seeded random subset of ``limit`` out of ``n`` (all when fewer)."""
    if limit is None or n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def _point_values(scan: np.ndarray, frame_id: int, flow: FlowPairs | None,
                  colour: str) -> np.ndarray:
    """The value each scan point is coloured by (see :class:`ViewFrame`)."""
    if colour == "height":
        return scan[:, 2].astype(np.float64)
    if colour == "intensity":
        return scan[:, 3].astype(np.float64)
    if colour == "ground":
        return preprocess.ground_mask(scan[:, :3].astype(np.float64)).astype(np.float64)
    values = np.full(len(scan), np.nan)
    if flow is None or frame_id not in flow.frame_ids:
        return values
    after = flow.neighbours(frame_id)[1]
    if after is not None:  # this scan's flow points, by how far they move to the next frame
        vectors = flow.flow(frame_id, after)
        if vectors is not None:
            values[flow.points(frame_id)[0]] = np.linalg.norm(vectors, axis=1)
    return values
