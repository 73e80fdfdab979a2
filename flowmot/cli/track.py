"""`flowmot track`: run FlowMOT or AB3DMOT over a KITTI-layout root, online, frame by frame.

Per sequence of the split: read the kept frames (``--hz`` down-samples a
10 Hz sequence; 5 Hz keeps the even frames), convert the category's
detections to the LiDAR frame, preprocess each cloud (expanded field of view,
RANSAC ground label; flow uses the non-ground points inside the expanded
view), estimate scene flow between consecutive kept frames through the
on-disk cache, step the tracker, and write every output tracklet with its
score in KITTI tracking format (18 columns) to ``RESULTS/data/SSSS.txt``,
plus ``RESULTS/run.json`` (configuration, kept frames per sequence,
tracker-only timing with flow time apart). See ``docs/tracking.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flowmot.cli.args import finite_float, positive_float

TRACKERS = ("flowmot", "ab3dmot", "ab3dmot-dt")
FLOWS = ("flownet3d", "icp", "nn", "zero", "oracle")
#: A fallback share of FlowMOT's motion predictions above this is printed (issue 16).
FALLBACK_WARN_SHARE = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="KITTI-layout root")
    parser.add_argument("--out", required=True, type=Path, help="results folder (RESULTS)")
    parser.add_argument("--split", default="val", help="train | val | all (default val)")
    parser.add_argument("--tracker", default="flowmot", choices=TRACKERS,
                        help="ab3dmot-dt: AB3DMOT told the frame step (not in the original)")
    parser.add_argument("--flow", default="flownet3d", choices=FLOWS,
                        help="scene-flow estimator for FlowMOT; oracle uses label_02 + oxts")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="FlowNet3D checkpoint (default: the shipped one)")
    parser.add_argument("--device", default="cpu", help="torch device for FlowNet3D")
    parser.add_argument("--category", default="Car", help="Car | Pedestrian | Cyclist")
    parser.add_argument("--detections", default=None,
                        help="detection folder under ROOT/detection (default: the one "
                             "named *_<category>_<split>, else per sequence the one "
                             "*_<category>_* folder holding it)")
    parser.add_argument("--hz", type=positive_float, default=10.0,
                        help="frame rate to track at (10 Hz data: 10, 5, 2.5, ...)")
    parser.add_argument("--drop-frames", default="",
                        help="comma-separated frame ids to drop from every sequence "
                             "(simulated sensor drop-outs; applied after --hz)")
    parser.add_argument("--fov-margin", type=finite_float(0.0, 180.0), default=None,
                        help="degrees added to each side of the camera field of view, "
                             "0..180 (default: flowmot.preprocess's)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="scene-flow cache folder (default ROOT/cache/scene_flow)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    parser.add_argument("--allow-missing-lidar", action="store_true",
                        help="FlowMOT: go on when kept frames have no usable scan (missing "
                             "or 0-byte .bin, or the previous frame's scan repeated); those "
                             "frames predict every tracklet from the fallback")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def detection_names(root: Path, category: str, split: str, sequences: list[str]) -> dict[str, str]:
    """Detection folder of each sequence when ``--detections`` is not given.

    The one folder under ``ROOT/detection`` named ``*_<category>_<split>``
    serves every sequence. Without one (e.g. ``--split all`` on a simulated
    root, whose detections sit in ``*_Car_train`` and ``*_Car_val``), each
    sequence takes the one ``*_<category>_*`` folder holding its file.

    Raises:
        InputError: none or several folders fit (the message lists what exists).
    """
    from flowmot.errors import InputError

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


def _flow_estimator(args: argparse.Namespace):
    """The estimator for --flow (None for oracle, which is built per frame pair)."""
    if args.flow == "oracle":
        return None
    try:
        from flowmot.flow import make_estimator
    except ImportError:
        try:
            from flowmot.flow.estimators import make_estimator
        except ImportError as error:
            if args.flow == "zero":
                return _ZeroFlow()
            from flowmot.errors import InputError

            raise InputError(f"--flow {args.flow} needs flowmot.flow ({error})") from None
    return make_estimator(args.flow, checkpoint=args.checkpoint, device=args.device)


class _ZeroFlow:
    """Zero flow, used only where flowmot.flow is unavailable."""

    cache_key = "zero"

    def estimate(self, pc1, pc2):
        import numpy as np

        return np.zeros((len(pc1), 3), np.float32)


def _label_boxes(frame, calib):
    """Ground-truth boxes (LiDAR) and track ids of a frame, DontCare and bad rows dropped."""
    import numpy as np

    labels = frame.labels.without_dontcare()
    boxes = labels.boxes_lidar(calib)
    ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 3:6] > 0).all(axis=1)
    return boxes[ok], labels.track_id[ok]


def _parse_frame_list(text: str) -> list[int]:
    """``"177,178, 179"`` -> ``[177, 178, 179]``.

    Raises:
        InputError: an entry is not a non-negative integer.
    """
    from flowmot.errors import InputError

    frames = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        if not token.isdigit():
            raise InputError(f"--drop-frames: {token!r} is not a frame number")
        frames.append(int(token))
    return sorted(set(frames))


def _git_hash() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _frame_rows(kitti, tracklets, frame_index: int, calib):
    """Tracklets of one frame -> KITTI tracking rows (2D box and alpha from the detection)."""
    import numpy as np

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


@dataclass(frozen=True)
class _Settings:
    category: str
    tracker: str
    flow: str | None  # None: the tracker takes no flow
    estimator: object
    cache: object
    keep_every: int
    fov_margin_deg: float
    allow_missing_lidar: bool = False


def _unusable_scan(path: Path, what: str, allow: bool) -> None:
    """A kept frame without a usable scan: an error unless --allow-missing-lidar."""
    from flowmot.errors import InputError

    if not allow:
        raise InputError(f"{what}; FlowMOT would predict this frame from the fallback only "
                         "(pass --allow-missing-lidar to go on)", path)


def _check_scans(readers, kept: dict, allow: bool) -> None:
    """Before any work: every kept frame of a flow-using tracker has a non-empty ``.bin``."""
    from flowmot.errors import InputError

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


def _track_sequence(reader, frame_ids: list[int], settings: _Settings, totals: dict, tick):
    """Track one sequence's kept frames; returns its rows, its run.json summary, the tracker."""
    import numpy as np

    from flowmot import kitti, preprocess
    from flowmot.track import BoxOracleFlow, FrameDetections, ego_motion, make_tracker

    tracker = make_tracker(settings.tracker, keep_every=settings.keep_every)
    half_fov = preprocess.camera_half_fov_deg(reader.calib)
    parts, missing_bins, invalid = [], [], 0
    last_digest = None  # SHA-1 of the previous kept frame's scan
    prev = None  # (frame index, non-ground points, KittiFrame) of the previous kept frame
    for frame_index in frame_ids:
        start = time.perf_counter()
        frame = reader[frame_index]
        dets = frame.detections.of_type(settings.category)
        detections = FrameDetections.from_boxes(
            dets.boxes_lidar(reader.calib), dets.score, settings.category, dets.bbox, dets.alpha)
        invalid += int((~detections.valid_mask()).sum())
        points = flow = None
        if settings.flow is not None:
            path = reader.velodyne_path(frame_index)
            if path.is_file():
                points = kitti.read_velodyne(path)[:, :3].astype(np.float64)
                digest = hashlib.sha1(points.tobytes()).digest()
                if len(points) == 0 or digest == last_digest:  # 0-byte, or a repeated scan
                    _unusable_scan(path, "is empty (0 points)" if len(points) == 0 else
                                   "holds the same scan as the previous kept frame",
                                   settings.allow_missing_lidar)
                    missing_bins.append(frame_index)
                    points = None
                last_digest = digest
            else:
                missing_bins.append(frame_index)
        totals["read_s"] += time.perf_counter() - start
        if points is not None:
            start = time.perf_counter()
            points = preprocess.flow_input_points(points, half_fov, settings.fov_margin_deg)
            totals["preprocess_s"] += time.perf_counter() - start
        if prev is not None and prev[1] is not None and points is not None \
                and len(prev[1]) and len(points):
            estimator = settings.estimator
            if settings.flow == "oracle":
                estimator = BoxOracleFlow(
                    *_label_boxes(prev[2], reader.calib), *_label_boxes(frame, reader.calib),
                    None if frame.pose_world_lidar is None
                    else ego_motion(prev[2].pose_world_lidar, frame.pose_world_lidar))
            flow = settings.cache.flow(estimator, reader.sequence, prev[0], frame_index,
                                       prev[1], points)
        gap = frame_index - prev[0] if prev is not None else settings.keep_every
        tracklets = tracker.update(detections, points=points, flow=flow, frame_gap=gap)
        if len(tracklets):
            parts.append(_frame_rows(kitti, tracklets, frame_index, reader.calib))
        prev = (frame_index, points, frame)
        tick(1)
    rows = kitti.TrackingRows.concat(parts) if parts else kitti.TrackingRows.empty(True)
    summary = {
        "frames_total": int(reader.n_frames), "frames_kept": len(frame_ids),
        "rows": len(rows), "tracks": len(set(rows.track_id.tolist())),
        "invalid_detections_dropped": invalid, "missing_velodyne": missing_bins,
    }
    if hasattr(tracker, "flow_predictions"):
        summary["predictions_from_flow"] = tracker.flow_predictions
        summary["predictions_by_fallback"] = tracker.fallback_predictions
    return rows, summary, tracker


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from flowmot import kitti, preprocess
    from flowmot.cache import FlowCache
    from flowmot.errors import InputError
    from flowmot.io import atomic_write_json, check_output_dir, make_output_dir, remove_empty_dirs

    root = Path(args.data)
    if not root.is_dir():
        raise InputError("data root not found", root)
    if args.category not in kitti.TYPE_IDS:
        raise InputError(f"--category must be one of {sorted(kitti.TYPE_IDS)}, got "
                         f"{args.category!r}")
    check_output_dir(args.out, "--out")
    if args.cache is not None and not args.no_cache and args.cache.exists() \
            and not args.cache.is_dir():
        raise InputError("--cache: exists and is a file, not a folder", args.cache)
    sequences = kitti.split_sequences(root, args.split)
    det_names = ({seq: args.detections for seq in sequences} if args.detections
                 else detection_names(root, args.category, args.split, sequences))
    keep_every = kitti.keep_every_for_hz(args.hz)
    drop = _parse_frame_list(args.drop_frames)
    uses_flow = args.tracker == "flowmot"
    estimator = _flow_estimator(args) if uses_flow else None
    margin = preprocess.DEFAULT_FOV_MARGIN_DEG if args.fov_margin is None else args.fov_margin
    cache = FlowCache(None if args.no_cache else (args.cache or root / "cache" / "scene_flow"))

    readers = [kitti.KittiSequence(root, seq, detections=det_names[seq], load_points=False)
               for seq in sequences]
    kept = {r.sequence: kitti.downsample_frames(r.frame_ids, keep_every, drop) for r in readers}
    if uses_flow and args.flow == "oracle" and any(r.labels is None for r in readers):
        missing = next(r for r in readers if r.labels is None)
        raise InputError("--flow oracle needs ground-truth labels",
                         kitti.label_path(root, missing.sequence))
    if uses_flow:
        _check_scans(readers, kept, args.allow_missing_lidar)

    out_created = make_output_dir(args.out, "--out")  # checked: writable, not a file, not full
    staging = Path(tempfile.mkdtemp(prefix=".data.tmp-", dir=args.out))
    record = {"sequences": {}, "kept_frames": {}}
    totals = {"frames": 0, "tracker_s": 0.0, "preprocess_s": 0.0, "read_s": 0.0}
    tracker_config: dict = {}
    progress = tqdm(total=sum(len(v) for v in kept.values()), desc=f"track {args.tracker}",
                    unit="frame", disable=args.quiet)
    settings = _Settings(args.category, args.tracker, args.flow if uses_flow else None,
                         estimator, cache, keep_every, margin, args.allow_missing_lidar)
    try:
        for reader in readers:
            seq = reader.sequence
            rows, summary, tracker = _track_sequence(reader, kept[seq].tolist(), settings,
                                                     totals, progress.update)
            kitti.write_tracking(staging / f"{seq}.txt", rows)
            tracker_config = tracker.config()
            totals["frames"] += tracker.timing.frames
            totals["tracker_s"] += tracker.timing.tracker_s
            record["kept_frames"][seq] = kept[seq].tolist()
            record["sequences"][seq] = summary
        _publish(staging, args.out / "data")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        remove_empty_dirs(out_created)  # a failed run leaves no empty --out it made
        raise
    finally:
        progress.close()
        shutil.rmtree(staging, ignore_errors=True)

    record["config"] = {
        "data": str(root.resolve()), "split": args.split, "sequences": sequences,
        "category": args.category, "detections": sorted(set(det_names.values())),
        "hz": args.hz,
        "keep_every": keep_every, "drop_frames": drop,
        "tracker": tracker_config or {"tracker": args.tracker},
        "flow": args.flow if uses_flow else None,
        "flow_cache_key": getattr(estimator, "cache_key", "oracle-boxes-v1" if uses_flow
                                  and args.flow == "oracle" else None),
        "checkpoint": None if args.checkpoint is None else str(args.checkpoint),
        "preprocess": {"half_fov_deg": "from calib P2", "fov_margin_deg": margin,
                       "ground": "ground_mask(patchwork)"},
        "cache": None if cache.root is None else str(cache.root), "git": _git_hash(),
    }
    frames = max(totals["frames"], 1)
    record["timing"] = {
        "frames": totals["frames"], "tracker_s": totals["tracker_s"],
        "tracker_fps": totals["frames"] / totals["tracker_s"] if totals["tracker_s"] else None,
        "flow_s": cache.stats.compute_s, "flow_pairs_computed": cache.stats.misses,
        "flow_pairs_cached": cache.stats.hits, "preprocess_s": totals["preprocess_s"],
        "read_s": totals["read_s"], "tracker_ms_per_frame": 1e3 * totals["tracker_s"] / frames,
    }
    atomic_write_json(args.out / "run.json", record)
    _report_fallback(record["sequences"])
    print(f"flowmot track: {len(sequences)} sequences, {totals['frames']} frames -> "
          f"{args.out / 'data'}; tracker {record['timing']['tracker_ms_per_frame']:.2f} ms/frame, "
          f"flow {cache.stats.compute_s:.1f} s ({cache.stats.misses} computed, "
          f"{cache.stats.hits} cached)")
    return 0


def _report_fallback(sequences: dict) -> None:
    """Print FlowMOT's fallback share (predictions made without flow) when above a few %."""
    import warnings

    from flowmot.errors import FlowMOTWarning

    by_flow = sum(s.get("predictions_from_flow", 0) for s in sequences.values())
    by_fallback = sum(s.get("predictions_by_fallback", 0) for s in sequences.values())
    missing = sum(len(s.get("missing_velodyne", [])) for s in sequences.values())
    total = by_flow + by_fallback
    if total and by_fallback / total > FALLBACK_WARN_SHARE:
        warnings.warn(f"{by_fallback} of {total} motion predictions "
                      f"({100 * by_fallback / total:.1f}%) came from the fallback, not from "
                      f"scene flow ({missing} kept frames without a usable scan; the rest: "
                      "too few flow points in the box); see run.json", FlowMOTWarning,
                      stacklevel=2)


def _publish(staging: Path, target: Path) -> None:
    """Move the finished results folder into place, replacing an older one."""
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{time.time_ns()}")
        target.rename(old)
    staging.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
