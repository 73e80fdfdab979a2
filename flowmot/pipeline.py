"""The tracking pipeline: a KITTI-layout root's split tracked into result files.

:func:`track_root` is ``flowmot track`` without the argument parsing: it runs the online
loop (:func:`flowmot.online.track_sequence`) over each sequence of a root's split and
writes KITTI tracking rows and ``run.json``. See docs/architecture.md ("Data flow").
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowmot import kitti, preprocess
from flowmot.cache import FlowCache
from flowmot.errors import InputError
from flowmot.io import atomic_write_json, check_output_dir, make_output_dir, remove_empty_dirs
from flowmot.online import LoopStats, flow_source, kitti_frames, track_sequence, unusable_scan
from flowmot.track import TRACKERS, FrameTracklets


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
    device: str = "auto"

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
                unusable_scan(path, "velodyne file not found", allow)
            elif path.stat().st_size == 0:
                unusable_scan(path, "is empty (0 bytes)", allow)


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
    stats = LoopStats()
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
