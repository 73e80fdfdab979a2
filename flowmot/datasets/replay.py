"""Replay a KITTI tracking sequence's labelled objects with lidar_sim (``simulate --replay``).

Each labelled object (DontCare aside) becomes an actor exactly where its label puts it,
frame by frame: the label's box through the sequence's calib into the LiDAR frame, and
from there into a level world by the frame's ego pose. The ego poses are the planar part
(x, y, heading) of the root's oxts when it has them, else estimated from the labels
themselves (:func:`flowmot.kitti.ego.ego_from_labels`). The LiDAR stands at the height
the labels imply (frame by frame, from the bottoms of the nearby boxes: ``sensor_heights``)
over a level, slightly rough ground at z = 0, and a static world is laid along the ego path
(:mod:`flowmot.datasets.replay_world`). Scans, exact scene flow and simulated detections
are written in the layout of :mod:`flowmot.datasets.export`; the label and calib files
are copied unchanged, as are the root's detection files of the replayed sequences.

What the replay cannot know: objects never labelled (outside the camera's view, or too
far), and the real street around them; an object whose label ends leaves the scene, and
its flow into the next frame follows its last motion (constant velocity, counted).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowmot.boxes import iou3d, transform_boxes, wrap_angle
from flowmot.datasets.export import ORIGIN_LAT_LON_ALT, frame_detections, sequence_seeds
from flowmot.datasets.npz import save_npz
from flowmot.detector import DEFAULT_DETECTOR, DETECTED_CATEGORIES, detector_name, make_detector
from flowmot.errors import InputError
from flowmot.io import json_text

SHAPE_OF = {"Car": "car", "Van": "van", "Truck": "truck", "Pedestrian": "pedestrian",
            "Person_sitting": "pedestrian", "Person": "pedestrian", "Cyclist": "cyclist",
            "Tram": "truck", "Misc": "box"}  # lidar_sim shapes of KITTI's label types
ROUGHNESS = 0.02  # [m] ground bumps (envs' default); no swell: the boxes' heights are real
HZ = 10.0  # KITTI tracking's frame rate
NEAR_M = 25.0  # [m] boxes this close tell the road's height under the LiDAR
HEIGHT_WINDOW = 5  # [frames] half window of the running median of that height
WORLDS = ("roadside", "flat")  # what is laid around the replayed objects


@dataclass(frozen=True)
class ReplaySettings:
    """What a replayed root is made from (recorded in the root).

    Attributes:
        source: the KITTI tracking root replayed (absolute path); sequences: its ids;
        lidar: lidar_sim preset; detector: flowmot.detector preset or model JSON;
        seed: master seed (scan noise, detector, static world);
        world: ``roadside`` (sidewalks, poles, trees, hedges along the path, a slightly
        rough ground) or ``flat`` (the objects on a flat plane, nothing else).
    """

    source: str
    sequences: tuple[str, ...]
    lidar: str = "hdl64e"
    detector: str = DEFAULT_DETECTOR
    seed: int = 0
    world: str = "roadside"

    def as_dict(self) -> dict[str, Any]:
        return {"replay": True, **asdict(self), "sequences": list(self.sequences)}


@dataclass(eq=False)
class SourceSequence:
    """One sequence of the replayed root, read and checked."""

    seq: str
    split: str  # KITTI's standard split holding it (names its detection folders)
    label_path: Path
    calib_path: Path
    rows: Any  # kitti.TrackingRows without DontCare
    calib: Any  # kitti.Calib
    oxts: np.ndarray | None
    n_frames: int


def read_source(root: Path, subset: str, seq: str) -> SourceSequence:
    """Read a sequence's labels, calib and oxts and refuse what cannot be replayed.

    Raises:
        InputError: a malformed file, an oxts file shorter than the labels, a box of zero
            or negative size, one track id twice in a frame (``file:line: reason``), or a
            calib without the IMU-to-LiDAR transform.
    """
    from flowmot import kitti
    from flowmot.kitti._text import data_line_numbers

    sequence = kitti.KittiSequence(root, seq, load_points=False, subset=subset)
    label_path = kitti.label_path(root, seq, subset)
    if sequence.labels is None:
        raise InputError("no label file: nothing to replay", label_path)
    every = sequence.labels
    keep = ~every.dontcare_mask()
    lines = np.asarray(data_line_numbers(label_path, "label"), np.int64)[keep]
    rows = every.select(keep)
    small = np.flatnonzero(np.any(rows.dims_hwl <= 0, axis=1))
    if len(small):
        raise InputError(f"box of size h, w, l = {rows.dims_hwl[small[0]].tolist()} (must be "
                         "> 0)", label_path, int(lines[small[0]]))
    key = rows.frame * (int(rows.track_id.max(initial=0)) + 1) + rows.track_id
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        twice = np.flatnonzero(key == key[first[np.argmax(counts > 1)]])[1]
        raise InputError(f"track {int(rows.track_id[twice])} appears twice in frame "
                         f"{int(rows.frame[twice])}", label_path, int(lines[twice]))
    calib_path = kitti.calib_path(root, seq, subset)
    if sequence.calib.Tr_imu_velo is None:
        raise InputError("calib has no Tr_imu_to_velo (Tr_imu_velo): the replay writes its "
                         "poses as oxts through it", calib_path)
    split = "val" if seq in kitti.KITTI_VAL_SEQUENCES else "train"
    return SourceSequence(seq, split, label_path, calib_path, rows, sequence.calib,
                          sequence.oxts, sequence.n_frames)


@dataclass(eq=False)
class ReplayPlan:
    """Where everything is in every frame of a replayed sequence (world frame, level)."""

    poses: np.ndarray  # (F, 4, 4) world-from-LiDAR, level, at ``height`` over the ground
    height: np.ndarray  # (F,) [m] LiDAR above the ground (z = 0)
    boxes_lidar: list[np.ndarray]  # per frame, (K, 7) the labels' boxes, LiDAR frame
    boxes_world: list[np.ndarray]  # per frame, (K, 7)
    rows: list[Any]  # per frame, its label rows
    oxts_source: str  # "kitti" or "labels"
    reliable: np.ndarray  # (F,) ego motion fitted (always True with oxts)


def sensor_heights(frames: np.ndarray, boxes_lidar: np.ndarray, n_frames: int,
                   default: float) -> np.ndarray:
    """Per frame, the LiDAR's height over the road the labels stand on: minus the median
    bottom height of the boxes within ``NEAR_M`` (LiDAR frame), filled in from the nearest
    frames that have such boxes (``default`` when none has), then a running median over
    ``2 * HEIGHT_WINDOW + 1`` frames. Replayed on a level ground at z = 0, near objects
    stand on it; on a real slope the far ones float or sink by the slope's rise."""
    near = np.hypot(boxes_lidar[:, 0], boxes_lidar[:, 1]) <= NEAR_M
    bottoms = boxes_lidar[:, 2] - boxes_lidar[:, 5] / 2
    raw = np.full(n_frames, np.nan)
    for f in np.unique(frames[near]):
        raw[f] = -np.median(bottoms[near & (frames == f)])
    known = np.flatnonzero(np.isfinite(raw))
    if len(known) == 0:
        return np.full(n_frames, float(default))
    raw = np.interp(np.arange(n_frames), known, raw[known])
    padded = np.pad(raw, HEIGHT_WINDOW, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * HEIGHT_WINDOW + 1)
    return np.median(windows, axis=1)


def plan_sequence(src: SourceSequence, mount_height: float) -> ReplayPlan:
    """Ego poses, sensor height and the per-frame boxes of a source sequence."""
    from flowmot import kitti
    from flowmot.kitti.ego import ego_from_labels
    from lidar_sim import sensor_pose

    boxes = src.rows.boxes_lidar(src.calib)
    if src.oxts is not None and src.calib.Tr_imu_velo is not None:
        full, source = kitti.oxts_to_lidar_poses(src.oxts, src.calib), "kitti"
        reliable = np.ones(src.n_frames, bool)
    else:
        estimate = ego_from_labels(src.rows, src.calib, src.n_frames)
        full, source, reliable = estimate.poses_world_lidar, "labels", estimate.reliable
    height = sensor_heights(src.rows.frame, boxes, src.n_frames, mount_height)
    yaw = np.arctan2(full[:, 1, 0], full[:, 0, 0])
    poses = np.stack([sensor_pose(p[0, 3], p[1, 3], a, h)
                      for p, a, h in zip(full, yaw, height, strict=True)])
    per_lidar, per_world, per_rows = [], [], []
    for f in range(src.n_frames):
        at = src.rows.frame == f
        per_lidar.append(boxes[at])
        per_world.append(transform_boxes(boxes[at], poses[f]) if at.any() else np.zeros((0, 7)))
        per_rows.append(src.rows.select(at))
    return ReplayPlan(poses, height, per_lidar, per_world, per_rows, source, reliable)


def _scene(plan: ReplayPlan, f: int, structures, terrain, extra: list | None = None):
    from lidar_sim import Actor, Scene

    rows = plan.rows[f]
    actors = [Actor(int(i), c, b, SHAPE_OF.get(c, "box"))
              for i, c, b in zip(rows.track_id, rows.type, plan.boxes_world[f], strict=True)]
    return Scene(actors + list(extra or ()), ground_z=0.0, structures=structures,
                 terrain=terrain)


def _carried_on(plan: ReplayPlan, f: int) -> list:
    """Actors of frame ``f`` without a label at ``f + 1``, moved on by their last motion
    (from frame ``f - 1``; none known: left in place), for the flow into ``f + 1``."""
    from lidar_sim import Actor

    rows, nxt = plan.rows[f], set(plan.rows[f + 1].track_id.tolist())
    prev = {int(i): b for i, b in zip(plan.rows[f - 1].track_id, plan.boxes_world[f - 1],
                                      strict=True)} if f > 0 else {}
    out = []
    for i, c, b in zip(rows.track_id, rows.type, plan.boxes_world[f], strict=True):
        if int(i) in nxt:
            continue
        moved = b.copy()
        if int(i) in prev:
            moved[:3] += b[:3] - prev[int(i)][:3]
            moved[6] = wrap_angle(b[6] + wrap_angle(b[6] - prev[int(i)][6]))
        out.append(Actor(int(i), c, moved, SHAPE_OF.get(c, "box")))
    return out


def _overlapping_pairs(boxes_lidar: np.ndarray) -> int:
    """Pairs of boxes of one frame that overlap in 3-D (replayed as they are, counted)."""
    if len(boxes_lidar) < 2:
        return 0
    iou = iou3d(boxes_lidar, boxes_lidar)
    return int(np.triu(iou > 0, k=1).sum())


def replay_sequence(partial: Path, index: int, src: SourceSequence, settings: ReplaySettings,
                    progress: Callable[[int], None] = lambda n: None) -> dict[str, Any]:
    """Cast and write one sequence under ``partial`` (the layout of the export); returns
    its record (what was estimated, counted or carried on)."""
    import lidar_sim
    from flowmot import kitti
    from flowmot.datasets.replay_world import roadside_world

    spec = lidar_sim.get_lidar_spec(settings.lidar)
    plan = plan_sequence(src, spec.mount_height)
    env_seed, det_seed = sequence_seeds(settings.seed, index)
    world_seed, terrain_seed, scan_seed = np.random.SeedSequence(env_seed).generate_state(3)
    structures, terrain = (), None
    if settings.world == "roadside":
        every = np.concatenate(plan.boxes_world) if src.n_frames else np.zeros((0, 7))
        structures = roadside_world(plan.poses[:, :2, 3], np.arctan2(plan.poses[:, 1, 0],
                                    plan.poses[:, 0, 0]), every, int(world_seed))
        terrain = lidar_sim.Terrain(roughness_sd=ROUGHNESS, seed=int(terrain_seed))
    detector = make_detector(settings.detector, seed=det_seed)
    seq = src.seq
    for path in (kitti.velodyne_path(partial, seq, 0), kitti.scene_flow_path(partial, seq, 0),
                 kitti.oxts_path(partial, seq), kitti.label_path(partial, seq),
                 kitti.calib_path(partial, seq)):
        path.parent.mkdir(parents=True, exist_ok=True)
    counts = {"carried_on": 0, "overlapping_pairs": 0, "frames_without_labels": 0}
    det_parts, previous = [], None
    for f in range(src.n_frames):
        scene = _scene(plan, f, structures, terrain)
        scan = lidar_sim.cast_scan(scene, spec, plan.poses[f],
                                   np.random.default_rng([int(scan_seed), f]))
        kitti.write_velodyne(kitti.velodyne_path(partial, seq, f), scan.points)
        det_parts.append(_detections(f, plan, scan, src.calib, detector))
        counts["overlapping_pairs"] += _overlapping_pairs(plan.boxes_lidar[f])
        counts["frames_without_labels"] += int(len(plan.rows[f]) == 0)
        if previous is not None:
            prev_scan, prev_scene, carried = previous
            nxt = _scene(plan, f, structures, terrain, carried)
            flow = lidar_sim.scene_flow(prev_scan, prev_scene, nxt, plan.poses[f - 1],
                                        plan.poses[f])
            save_npz(kitti.scene_flow_path(partial, seq, f - 1), {
                "pos1": np.ascontiguousarray(prev_scan.xyz), "pos2": np.ascontiguousarray(scan.xyz),
                "flow": flow, "instance1": prev_scan.instance, "instance2": scan.instance,
                "ground1": prev_scan.ground, "ground2": scan.ground}, stored=("pos1", "pos2"))
        carried = _carried_on(plan, f) if f + 1 < src.n_frames else []
        counts["carried_on"] += len(carried)
        previous = (scan, scene, carried)
        progress(1)
    _write_files(partial, src, plan, settings, det_parts)
    return {"sequence": seq, "frames": src.n_frames, "oxts": plan.oxts_source,
            "ego_reliable_frames": int(plan.reliable.sum()),
            "sensor_height_m": round(float(np.median(plan.height)), 4),
            "structures": len(structures), **counts}


def _detections(f: int, plan: ReplayPlan, scan, calib, detector):
    rows = plan.rows[f]
    ids = rows.track_id
    info = {"boxes": plan.boxes_lidar[f], "categories": rows.type, "track_ids": ids,
            "num_points": np.array([(scan.instance == i).sum() for i in ids], np.int64),
            "lidar": {"points": scan.points, "instance": scan.instance, "ground": scan.ground},
            "ego_pose": plan.poses[f]}
    return frame_detections(f, info, calib, detector, -float(plan.height[f]),
                            (rows.truncated, rows.occluded))


@dataclass(frozen=True)
class StoredScan:
    """A replayed frame's scan read back from its root: the ``.bin`` points and the
    per-point instance and ground labels of its ``scene_flow`` pair."""

    points: np.ndarray
    instance: np.ndarray
    ground: np.ndarray

    @classmethod
    def read(cls, root: Path, seq: str, frame: int, n_frames: int) -> StoredScan:
        """Frame ``frame`` of ``seq``: labels from pair ``frame`` (the last frame: from
        the pair before it, as its second cloud)."""
        from flowmot import kitti

        pair, side = (frame, "1") if frame + 1 < n_frames else (frame - 1, "2")
        path = kitti.scene_flow_path(root, seq, pair)
        if not path.is_file():
            raise InputError("scene-flow pair not found: the root is not a complete replay",
                             path)
        with np.load(path) as pair_file:
            instance, ground = pair_file[f"instance{side}"], pair_file[f"ground{side}"]
        return cls(kitti.read_velodyne(kitti.velodyne_path(root, seq, frame)), instance, ground)


def replayed_settings(root: Path) -> ReplaySettings:
    """The settings a replayed root records (its dataset marker).

    Raises:
        InputError: no marker, or the root was not made by ``simulate --replay``.
    """
    from flowmot.datasets.layout import MARKER

    marker = root / MARKER
    try:
        found = json.loads(marker.read_text())["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError("no readable dataset marker: not a flowmot simulate root", marker) \
            from None
    if not found.get("replay"):
        raise InputError("not a replayed root (made without --replay)", marker)
    return ReplaySettings(found["source"], tuple(found["sequences"]), found["lidar"],
                          found["detector"], int(found["seed"]), found["world"])


def redetect_replay(root: str | os.PathLike[str], show_progress: bool = True) -> list[str]:
    """Run the replay's simulated detector again on a replayed root's own scans.

    Exactly what the replay did (the same plan from the source root's labels, the same
    seeds, the same per-frame inputs read back from the root), with the detector preset
    as the code defines it now: after a preset is recalibrated, this rewrites the root's
    ``detection/<detector>_<Category>_<split>`` files while the scans, and so the flow
    cache, stay valid. Returns the sequences rewritten.

    Raises:
        InputError: not a replayed root, its source root is gone, or a scan is missing.
    """
    from tqdm import tqdm

    import lidar_sim
    from flowmot.detector.data import root_subset

    root = Path(root)
    settings = replayed_settings(root)
    source = Path(settings.source)
    if not source.is_dir():
        raise InputError("the replayed source root is gone (its labels place the objects)",
                         source)
    mount_height = lidar_sim.get_lidar_spec(settings.lidar).mount_height
    sources = [read_source(source, root_subset(source), seq) for seq in settings.sequences]
    with tqdm(total=sum(s.n_frames for s in sources), unit="frame", desc="redetect",
              disable=not show_progress) as bar:
        for index, src in enumerate(sources):
            plan = plan_sequence(src, mount_height)
            detector = make_detector(settings.detector,
                                     seed=sequence_seeds(settings.seed, index)[1])
            parts = []
            for f in range(src.n_frames):
                scan = StoredScan.read(root, src.seq, f, src.n_frames)
                parts.append(_detections(f, plan, scan, src.calib, detector))
                bar.update(1)
            _write_detections(root, src, settings, parts)
    return [s.seq for s in sources]


def _write_files(partial: Path, src: SourceSequence, plan: ReplayPlan,
                 settings: ReplaySettings, det_parts: list) -> None:
    """Labels and calib copied, the replay's poses as oxts, the simulated detections."""
    from flowmot import kitti

    seq = src.seq
    shutil.copyfile(src.label_path, kitti.label_path(partial, seq))
    shutil.copyfile(src.calib_path, kitti.calib_path(partial, seq))
    imu = kitti.lidar_poses_to_imu_poses(plan.poses, src.calib)
    kitti.write_oxts(kitti.oxts_path(partial, seq),
                     kitti.poses_to_oxts(imu, ORIGIN_LAT_LON_ALT, hz=HZ))
    _write_detections(partial, src, settings, det_parts)


def _write_detections(root: Path, src: SourceSequence, settings: ReplaySettings,
                      det_parts: list) -> None:
    """One sequence's simulated detections, a file per detected category (atomic)."""
    from flowmot import kitti

    detections = kitti.Detections.concat(det_parts)
    for category in DETECTED_CATEGORIES:
        name = kitti.detection_folder_name(detector_name(settings.detector), category,
                                           src.split)
        path = kitti.detection_path(root, name, src.seq)
        path.parent.mkdir(parents=True, exist_ok=True)
        kitti.write_detections(path, detections.of_type(category))


def sequence_pieces(source: Path, seq: str, settings: ReplaySettings, split: str) -> list[str]:
    """Paths (relative to the root) of everything one replayed sequence owns: the layout of
    the export, its record, and the source's detection files copied."""
    from flowmot import kitti

    here = Path()
    pieces = [kitti.velodyne_dir(here, seq), kitti.calib_path(here, seq),
              kitti.label_path(here, seq), kitti.oxts_path(here, seq),
              kitti.scene_flow_path(here, seq, 0).parent, Path("replay") / f"{seq}.json"]
    name = detector_name(settings.detector)
    pieces += [kitti.detection_path(here, kitti.detection_folder_name(name, c, split), seq)
               for c in DETECTED_CATEGORIES]
    pieces += [Path("detection") / d.name / f"{seq}.txt" for d in _source_detections(source)
               if (d / f"{seq}.txt").is_file()]
    return [str(p) for p in dict.fromkeys(pieces)]


def _source_detections(source: Path) -> list[Path]:
    folder = source / "detection"
    return sorted(d for d in folder.iterdir() if d.is_dir()) if folder.is_dir() else []


def run_sequence(root: Path, index: int, src: SourceSequence, settings: ReplaySettings,
                 progress: Callable[[int], None]) -> None:
    """Replay one sequence into ``root`` atomically: written under ``.flowmot/partial``,
    moved into place, then marked complete (a re-run skips complete sequences)."""
    done = root / ".flowmot" / "complete" / src.seq
    if done.is_file():
        progress(src.n_frames)
        return
    source = Path(settings.source)
    partial = root / ".flowmot" / "partial" / src.seq
    shutil.rmtree(partial, ignore_errors=True)
    record = replay_sequence(partial, index, src, settings, progress)
    (partial / "replay").mkdir(parents=True, exist_ok=True)
    (partial / "replay" / f"{src.seq}.json").write_text(json_text(record, indent=1) + "\n")
    for d in _source_detections(source):
        if (d / f"{src.seq}.txt").is_file():
            (partial / "detection" / d.name).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(d / f"{src.seq}.txt", partial / "detection" / d.name / f"{src.seq}.txt")
    for piece in sequence_pieces(source, src.seq, settings, src.split):
        target = root / piece
        if target.is_dir():
            shutil.rmtree(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(partial / piece, target)
    done.parent.mkdir(parents=True, exist_ok=True)
    done.write_text(json_text(record) + "\n")
    shutil.rmtree(partial, ignore_errors=True)


def replay_dataset(out: str | os.PathLike[str], settings: ReplaySettings,
                   show_progress: bool = True, command: str = "") -> list[dict[str, Any]]:
    """Replay every sequence of ``settings`` into the root ``out``; returns their records.

    Raises:
        InputError: ``out`` inside the source root (or the reverse), an unknown lidar
            preset, or any bad input of :func:`read_source`.
    """
    from tqdm import tqdm

    import lidar_sim
    from flowmot.datasets.layout import claim_root
    from flowmot.detector import detector_model
    from flowmot.detector.data import root_subset
    from flowmot.kitti import write_split_file

    root, source = Path(out).resolve(), Path(settings.source).resolve()
    if root == source or source in root.parents or root in source.parents:
        raise InputError(f"--out must lie outside the replayed root {source} (and not hold "
                         "it): the source is never written", root)
    try:
        lidar_sim.get_lidar_spec(settings.lidar)
    except lidar_sim.LidarSimError as error:
        raise InputError(f"--lidar: {error}") from None
    detector_model(settings.detector)
    if settings.world not in WORLDS:
        raise InputError(f"--replay-world must be one of {', '.join(WORLDS)}, got "
                         f"{settings.world!r}")
    subset = root_subset(source)
    sources = [read_source(source, subset, seq) for seq in settings.sequences]
    claim_root(root, settings)
    total = sum(s.n_frames for s in sources)
    with tqdm(total=total, unit="frame", desc="replay", disable=not show_progress) as bar:
        for index, src in enumerate(sources):
            run_sequence(root, index, src, settings, bar.update)
    for split in ("train", "val"):
        (root / "splits").mkdir(exist_ok=True)
        write_split_file(root / "splits" / f"{split}.txt",
                         [s.seq for s in sources if s.split == split])
    records = [json.loads((root / "replay" / f"{s.seq}.json").read_text()) for s in sources]
    (root / "README").write_text(f"KITTI replay (flowmot simulate --replay)\n\nCommand: "
                                 f"{command}\nSource: {source}\nPer-sequence records: "
                                 "replay/SSSS.json (oxts: kitti = the planar part of the "
                                 "source's oxts, labels = estimated from the labels)\n")
    return records
