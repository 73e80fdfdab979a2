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
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flowmot import kitti, preprocess
from flowmot.cache import FlowCache
from flowmot.config import RegistryChoices, option
from flowmot.config import record as record_of
from flowmot.errors import InputError
from flowmot.flag_types import finite_float, positive_float
from flowmot.io import atomic_write_json, check_output_dir, make_output_dir, remove_empty_dirs
from flowmot.online import LoopStats, flow_source, kitti_frames, track_sequence, unusable_scan
from flowmot.track import TRACKERS, FrameTracklets


def frame_list(text: str | Iterable[int]) -> tuple[int, ...]:
    """``"177,178, 179"`` -> ``(177, 178, 179)`` (sorted, repeats dropped).

    Raises:
        InputError: an entry is not a non-negative integer.
    """
    if not isinstance(text, str):
        return tuple(sorted({int(f) for f in text}))
    frames = set()
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        if not token.isdigit():
            raise InputError(f"--drop-frames: {token!r} is not a frame number")
        frames.add(int(token))
    return tuple(sorted(frames))


@dataclass(frozen=True)
class TrackConfig:
    """Everything ``flowmot track`` is told besides its data root and results folder: each
    field is a flag (its docstring the help, ``flowmot.config``), and the run record
    (``run.json``'s ``config``) is this config as used."""

    split: str = "val"
    """train | val | all"""
    tracker: str = field(default="flowmot", metadata=option(
        choices=RegistryChoices("flowmot.track", "TRACKERS"), metavar="TRACKER"))
    """a registered tracker: {choices}; ab3dmot-dt is AB3DMOT told the frame step (not in the
    original)"""
    flow: str | None = field(default="flownet3d", metadata=option(
        choices=RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", needs_truth=False),
        metavar="FLOW"))
    """scene-flow estimator for trackers that use flow: {choices}; oracle uses label_02 +
    oxts"""
    checkpoint: Path | None = field(default=None, metadata=option(
        type=Path, default_text="the shipped one"))
    """FlowNet3D checkpoint"""
    device: str = "auto"
    """torch device for FlowNet3D (auto: CUDA when torch sees a GPU, else cpu)"""
    category: str = "Car"
    """KITTI class tracked: Car | Pedestrian | Cyclist"""
    detections: str | None = field(default=None, metadata=option(
        default_text="the one named *_<category>_<split>, else per sequence the one "
        "*_<category>_* folder holding it"))
    """detection folder under ROOT/detection"""
    hz: float = field(default=10.0, metadata=option(type=positive_float))
    """frame rate to track at (10 Hz data: 10, 5, 2.5, ...)"""
    drop_frames: tuple[int, ...] = field(default=(), metadata=option(convert=frame_list))
    """comma-separated frame ids to drop from every sequence (simulated sensor drop-outs;
    applied after --hz)"""
    fov_margin_deg: float = field(default=preprocess.DEFAULT_FOV_MARGIN_DEG, metadata=option(
        flag="--fov-margin", type=finite_float(0.0, 180.0)))
    """degrees added to each side of the camera field of view, 0..180"""
    cache: Path | None = field(default=None, metadata=option(
        type=Path, default_text="ROOT/cache/scene_flow"))
    """scene-flow cache folder"""
    use_cache: bool = field(default=True, metadata=option(negate="--no-cache"))
    """do not read or write the cache: flow is then computed only near the tracklets (the
    real-time path; a cache stores whole-cloud flow for later runs and flowmot view)"""
    progress: bool = field(default=True, metadata=option(negate="--quiet"))
    """no progress bar"""
    allow_missing_lidar: bool = False
    """FlowMOT: go on when kept frames have no usable scan (missing or 0-byte .bin, or the
    previous frame's scan repeated); those frames predict every tracklet from the fallback"""

    def __post_init__(self) -> None:
        object.__setattr__(self, "drop_frames", frame_list(self.drop_frames))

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


def track_root(root: Path, out: Path, config: TrackConfig) -> RootRun:
    """``flowmot track`` as a function: track a root's split, write ``out/data`` + ``run.json``.

    Per sequence of the split it reads the kept frames (:func:`flowmot.online.kitti_frames`),
    runs :func:`flowmot.online.track_sequence` with a fresh registered tracker and the
    configured flow source, and writes every output tracklet with its score in KITTI
    tracking format (18 columns) to ``out/data/SSSS.txt`` (the folder is replaced only
    when all sequences are done), plus ``out/run.json``: the config as used
    (:func:`flowmot.config.record`, with the data root), what the run resolved from it
    (sequences, detection folders, kept frames, the tracker's parameters, the flow's
    cache key) and what it measured (per-sequence counts, timing; flow time apart from
    the tracker's). See ``docs/tracking.md``.

    Raises:
        InputError: a missing root, an unknown category/tracker/estimator, no fitting
            detection folder, labels missing for the box oracle, a kept frame without a
            usable scan (unless ``config.allow_missing_lidar``).
    """
    run = _TrackRun(Path(root), Path(out), config)
    for step in (run.check_arguments, run.open_sequences, run.check_inputs, run.track,
                 run.write_record):
        step()
    return run.result


class _TrackRun:
    """The steps of :func:`track_root`, in the order it runs them, sharing their state."""

    def __init__(self, root: Path, out: Path, config: TrackConfig) -> None:
        self.root, self.out, self.config = root, out, config
        self.result = RootRun({"sequences": {}, "kept_frames": {}})
        self.stats = LoopStats()
        self.source = None  # the flow source, for trackers that use flow
        self.flow_entry = None
        self.tracker_parameters: dict = {}
        self.frames, self.tracker_s = 0, 0.0

    def check_arguments(self) -> None:
        """Names and places, before anything is read: root, category, tracker, out, cache."""
        config = self.config
        if not self.root.is_dir():
            raise InputError("data root not found", self.root)
        if config.category not in kitti.TYPE_IDS:
            raise InputError(f"--category must be one of {sorted(kitti.TYPE_IDS)}, got "
                             f"{config.category!r}")
        TRACKERS.entry(config.tracker)
        check_output_dir(self.out, "--out")
        cache = config.cache
        if cache is not None and config.use_cache and Path(cache).exists() \
                and not Path(cache).is_dir():
            raise InputError("--cache: exists and is a file, not a folder", cache)

    def open_sequences(self) -> None:
        """The split's sequences, their detection folders, the flow source, the readers and
        the kept frames."""
        config = self.config
        self.sequences = kitti.split_sequences(self.root, config.split)
        self.detections = ({seq: config.detections for seq in self.sequences}
                           if config.detections else
                           detection_names(self.root, config.category, config.split,
                                           self.sequences))
        self.flow_cache = FlowCache(None if not config.use_cache
                                    else (config.cache or self.root / "cache" / "scene_flow"))
        if config.uses_flow:
            from flowmot.flow.estimators import ESTIMATORS

            self.flow_entry = ESTIMATORS.entry(config.flow)
            self.source = flow_source(config.flow, self.flow_cache,
                                      checkpoint=config.checkpoint, device=config.device)
        self.readers = [kitti.KittiSequence(self.root, seq, detections=self.detections[seq],
                                            load_points=False) for seq in self.sequences]
        self.kept = {r.sequence: kitti.downsample_frames(r.frame_ids, config.keep_every,
                                                         list(config.drop_frames))
                     for r in self.readers}

    @property
    def needs_labels(self) -> bool:
        return self.flow_entry is not None and bool(self.flow_entry.needs_labels)

    def check_inputs(self) -> None:
        """Labels for a flow that needs them; a usable scan for every kept frame with flow."""
        if self.needs_labels and any(r.labels is None for r in self.readers):
            missing = next(r for r in self.readers if r.labels is None)
            raise InputError(f"--flow {self.config.flow} needs ground-truth labels",
                             kitti.label_path(self.root, missing.sequence))
        if self.source is not None:
            _check_scans(self.readers, self.kept, self.config.allow_missing_lidar)

    def track(self) -> None:
        """Every sequence tracked into a staging folder, then published as ``out/data``."""
        from tqdm import tqdm

        out_created = make_output_dir(self.out, "--out")  # writable, not a file, not full
        staging = Path(tempfile.mkdtemp(prefix=".data.tmp-", dir=self.out))
        bar = tqdm(total=sum(len(v) for v in self.kept.values()),
                   desc=f"track {self.config.tracker}", unit="frame",
                   disable=not self.config.progress)
        try:
            for reader in self.readers:
                rows = self._track_sequence(reader, bar)
                kitti.write_tracking(staging / f"{reader.sequence}.txt", rows)
            _publish(staging, self.out / "data")
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            remove_empty_dirs(out_created)  # a failed run leaves no empty --out it made
            raise
        finally:
            bar.close()
            shutil.rmtree(staging, ignore_errors=True)

    def _track_sequence(self, reader: kitti.KittiSequence, bar: Any) -> kitti.TrackingRows:
        """One sequence through the online loop: its rows, and its summary in the record."""
        config, seq, kept = self.config, reader.sequence, self.kept[reader.sequence]
        tracker = TRACKERS.create(config.tracker, keep_every=config.keep_every)
        frames = kitti_frames(reader, kept.tolist(), config.category,
                              with_points=self.source is not None,
                              with_labels=self.needs_labels,
                              allow_missing_lidar=config.allow_missing_lidar)
        parts, missing_bins, invalid = [], [], 0
        for step in track_sequence(
                frames, tracker, self.source, sequence=seq,
                half_fov_deg=preprocess.camera_half_fov_deg(reader.calib),
                fov_margin_deg=config.fov_margin_deg, keep_every=config.keep_every,
                stats=self.stats):
            invalid += step.invalid_detections
            if step.points_missing:
                missing_bins.append(step.index)
            if len(step.tracklets):
                parts.append(tracklets_to_rows(step.tracklets, step.index, reader.calib))
            bar.update(1)
        rows = kitti.TrackingRows.concat(parts) if parts else kitti.TrackingRows.empty(True)
        summary = {
            "frames_total": int(reader.n_frames), "frames_kept": len(kept),
            "rows": len(rows), "tracks": len(set(rows.track_id.tolist())),
            "invalid_detections_dropped": invalid, "missing_velodyne": missing_bins,
        }
        if config.uses_flow:
            summary["predictions_from_flow"] = tracker.flow_predictions
            summary["predictions_by_fallback"] = tracker.fallback_predictions
        self.tracker_parameters = tracker.config()
        self.frames += tracker.timing.frames
        self.tracker_s += tracker.timing.tracker_s
        self.result.record["kept_frames"][seq] = kept.tolist()
        self.result.record["sequences"][seq] = summary
        self.result.rows[seq] = rows
        return rows

    def write_record(self) -> None:
        """``run.json``: the config as used, what the run resolved, and its timing."""
        config, cache = self.config, self.flow_cache
        used = replace(config, flow=config.flow_name)
        record = self.result.record
        record["config"] = {"data": str(self.root.resolve()), **record_of(used)}
        record["resolved"] = {
            "sequences": self.sequences, "detections": sorted(set(self.detections.values())),
            "keep_every": config.keep_every,
            "tracker": self.tracker_parameters or {"tracker": config.tracker},
            "flow_cache_key": None if self.source is None else self.source.cache_key,
            "preprocess": {"half_fov_deg": "from calib P2",
                           "fov_margin_deg": config.fov_margin_deg,
                           "ground": "ground_mask(patchwork)"},
            "cache": None if cache.root is None else str(cache.root), "git": _git_hash(),
        }
        frames, tracker_s = self.frames, self.tracker_s
        record["timing"] = {
            "frames": frames, "tracker_s": tracker_s,
            "tracker_fps": frames / tracker_s if tracker_s else None,
            "flow_s": cache.stats.compute_s, "flow_pairs_computed": cache.stats.misses,
            "flow_pairs_cached": cache.stats.hits, "preprocess_s": self.stats.preprocess_s,
            "read_s": self.stats.read_s, "tracker_ms_per_frame": 1e3 * tracker_s / max(frames, 1),
        }
        atomic_write_json(self.out / "run.json", record)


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
