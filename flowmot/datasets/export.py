"""Simulated sequences written in the KITTI tracking layout (what ``flowmot simulate`` does).

One sequence = one episode of a :class:`envs.lidar_env.LidarTrafficEnv`,
written frame by frame into ``<root>/.flowmot/partial/SSSS/`` (a mirror of
the final layout) and moved into place when complete (:mod:`.layout`)::

    training/velodyne/SSSS/FFFFFF.bin   x, y, z, intensity float32
    training/calib/SSSS.txt             flowmot.kitti.default_calib(), tracking spelling
    training/label_02/SSSS.txt          objects in the camera view (see .labels)
    training/oxts/SSSS.txt              ego poses from a fixed geodetic origin
    scene_flow/SSSS/FFFFFF.npz          pair F -> F+1: pos1, pos2, flow, instance1/2, ground1/2
    detection/<detector>_<Category>_<split>/SSSS.txt   AB3DMOT format, camera view only

``pos1`` holds all points of velodyne frame F in file order, ``pos2`` all
points of frame F+1, ``flow`` the exact scene flow of pos1 into frame F+1's
LiDAR frame (docs/architecture.md's convention).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowmot.datasets.labels import (
    in_camera_view,
    occlusion_levels,
    truncation_levels,
    visible_fractions,
)
from flowmot.datasets.npz import save_npz
from flowmot.detector import (
    DEFAULT_DETECTOR,
    DETECTED_CATEGORIES,
    GroundTruthFrame,
    detector_name,
    make_detector,
)

# Geodetic origin of every simulated sequence (Karlsruhe, where KITTI drove).
ORIGIN_LAT_LON_ALT = (49.011, 8.4237, 112.0)
# What is labelled, as KITTI's annotations and AB3DMOT's PointRCNN detections cover it:
# objects in the camera view, within 70 m (PointRCNN's KITTI range is x <= 70.4 m; KITTI
# annotations beyond are rare), with at least 5 LiDAR points (a box needs a few points to
# be placed; fewer and every LiDAR detector misses it). Detections keep the same range.
LABEL_RANGE = 70.0  # [m] ground distance from the LiDAR
MIN_LABEL_POINTS = 5
IDLE = 1  # highway-env's IDLE meta-action (ignored by the autopilot ego)
MAX_ATTEMPTS = 8  # episodes drawn per sequence before one whose ego crashes is kept


@dataclass(frozen=True)
class SimulationSettings:
    """What a dataset is generated from (all of it is recorded in the root).

    Attributes:
        env: scenario name; sequences, frames: counts; hz: frame rate [Hz];
        speed_scale: traffic speed factor []; lidar: lidar_sim preset;
        detector: flowmot.detector preset name or model JSON path; seed: master seed;
        val_fraction: share of sequences in the val split [];
        env_config: further overrides of the scenario's env config (``envs.config``).
    """

    env: str = "highway"
    sequences: int = 4
    frames: int = 100
    hz: float = 10.0
    speed_scale: float = 1.0
    lidar: str = "hdl64e"
    detector: str = DEFAULT_DETECTOR
    seed: int = 0
    val_fraction: float = 0.5
    env_config: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def env_overrides(self) -> dict[str, Any]:
        """The env config of every sequence."""
        return {
            **self.env_config,
            "lidar": self.lidar,
            "frame_rate": float(self.hz),
            "speed_scale": float(self.speed_scale),
            "duration": self.frames / float(self.hz),
        }


def sequence_name(index: int) -> str:
    return f"{index:04d}"


def split_of(index: int, val_fraction: float) -> str:
    """``val`` for an evenly spread ``val_fraction`` of sequence indices, else ``train``."""
    f = float(val_fraction)
    return "val" if np.floor((index + 1) * f + 1e-9) > np.floor(index * f + 1e-9) else "train"


def sequence_seeds(seed: int, index: int, attempt: int = 0) -> tuple[int, int]:
    """(env seed, detector seed) of sequence ``index``, independent of every other sequence."""
    key = [int(seed), int(index)] + ([int(attempt)] if attempt else [])
    state = np.random.SeedSequence(key).generate_state(2)
    return int(state[0]), int(state[1])


class _EgoCrashed(Exception):
    """The ego collided: the episode is redrawn (see :func:`simulate_sequence`)."""


def simulate_sequence(partial_dir: Path, index: int, settings: SimulationSettings,
                      progress: Callable[[int], None] | None = None) -> int:
    """Simulate sequence ``index`` and write it under ``partial_dir`` (layout above).

    highway-env's IDM/MOBIL traffic occasionally runs into the ego at merges,
    roundabouts and junctions. An episode whose ego crashes is abandoned and
    redrawn with the next attempt's seeds (deterministic), up to
    :data:`MAX_ATTEMPTS`; the last attempt is kept whatever happens.

    Returns:
        The attempt kept (0 = the first episode drawn).
    """
    import shutil

    for attempt in range(MAX_ATTEMPTS):
        done = [0]

        def counted(n: int, done: list[int] = done) -> None:
            done[0] += n
            if progress is not None:
                progress(n)

        try:
            _simulate_attempt(partial_dir, index, settings, attempt,
                              allow_crash=attempt == MAX_ATTEMPTS - 1, progress=counted)
            return attempt
        except _EgoCrashed:
            shutil.rmtree(partial_dir, ignore_errors=True)
            if progress is not None:
                progress(-done[0])
    raise AssertionError("unreachable")


def _simulate_attempt(partial_dir: Path, index: int, settings: SimulationSettings, attempt: int,
                      allow_crash: bool, progress: Callable[[int], None]) -> None:
    from envs import make_lidar_env
    from flowmot import kitti
    from flowmot.kitti import layout

    seq = sequence_name(index)
    split = split_of(index, settings.val_fraction)
    env_seed, det_seed = sequence_seeds(settings.seed, index, attempt)
    env = make_lidar_env(settings.env, settings.env_overrides())
    detector = make_detector(settings.detector, seed=det_seed)
    calib = kitti.default_calib()
    lidar = env.lidar
    ray_dirs = lidar.ray_directions()
    ground_z = env.ground_z_lidar

    velodyne_dir = layout.velodyne_dir(partial_dir, seq)
    for path in (velodyne_dir / "x", layout.scene_flow_path(partial_dir, seq, 0),
                 layout.calib_path(partial_dir, seq), layout.label_path(partial_dir, seq),
                 layout.oxts_path(partial_dir, seq)):
        path.parent.mkdir(parents=True, exist_ok=True)

    label_parts, det_parts, poses = [], [], []
    previous: dict[str, np.ndarray] | None = None
    _, info = env.reset(seed=env_seed)
    for frame in range(settings.frames):
        if frame > 0:
            _, _, _, _, info = env.step(IDLE)
            if info["crashed"] and not allow_crash:
                env.close()
                raise _EgoCrashed
        info = env.labels()  # the scan and its labels (info keeps only stackable entries)
        scan = info["lidar"]
        points = scan["points"]
        kitti.write_velodyne(layout.velodyne_path(partial_dir, seq, frame), points)
        levels = _levels(info, calib, ray_dirs, lidar.n_beams)
        label_parts.append(_frame_labels(frame, info, calib, levels))
        det_parts.append(frame_detections(frame, info, calib, detector, ground_z, levels))
        poses.append(info["ego_pose"])
        current = {"xyz": np.ascontiguousarray(points[:, :3]), "instance": scan["instance"],
                   "ground": scan["ground"]}
        if previous is not None:
            save_npz(layout.scene_flow_path(partial_dir, seq, frame - 1), {
                "pos1": previous["xyz"], "pos2": current["xyz"],
                "flow": np.asarray(info["flow"], dtype=np.float32),
                "instance1": previous["instance"], "instance2": current["instance"],
                "ground1": previous["ground"], "ground2": current["ground"],
            }, stored=("pos1", "pos2"))
        previous = current
        progress(1)
    env.close()

    kitti.write_calib(layout.calib_path(partial_dir, seq), calib)
    kitti.write_tracking(layout.label_path(partial_dir, seq),
                         kitti.TrackingRows.concat(label_parts))
    imu_poses = kitti.lidar_poses_to_imu_poses(np.stack(poses), calib)
    kitti.write_oxts(layout.oxts_path(partial_dir, seq),
                     kitti.poses_to_oxts(imu_poses, ORIGIN_LAT_LON_ALT, hz=settings.hz))
    detections = kitti.Detections.concat(det_parts)
    for category in DETECTED_CATEGORIES:
        name = kitti.detection_folder_name(detector_name(settings.detector), category, split)
        path = layout.detection_path(partial_dir, name, seq)
        path.parent.mkdir(parents=True, exist_ok=True)
        kitti.write_detections(path, detections.of_type(category))


def _levels(info: dict[str, Any], calib: Any, ray_dirs: np.ndarray, n_beams: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """KITTI (truncated, occluded) levels of every object of the frame."""
    boxes, scan = info["boxes"], info["lidar"]
    truncated, _ = truncation_levels(boxes, calib)
    ray_index = scan["azimuth_index"].astype(np.int64) * n_beams + scan["ring"]
    fractions, _ = visible_fractions(boxes, info["track_ids"], ray_dirs, n_beams,
                                     scan["instance"], scan["range"], ray_index)
    return truncated, occlusion_levels(fractions)


def _frame_labels(frame: int, info: dict[str, Any], calib: Any,
                  levels: tuple[np.ndarray, np.ndarray]) -> Any:
    """Label rows of one frame: objects in the camera view with LiDAR points on them."""
    from flowmot import kitti

    boxes, ids = info["boxes"], info["track_ids"]
    _, visible = in_camera_view(boxes, calib)
    near = np.linalg.norm(boxes[:, :2], axis=1) <= LABEL_RANGE
    keep = visible & near & (info["num_points"] >= MIN_LABEL_POINTS)
    categories = [c for c, k in zip(info["categories"], keep, strict=True) if k]
    return kitti.TrackingRows.from_lidar_boxes(
        frame, ids[keep], categories, boxes[keep], calib,
        truncated=levels[0][keep], occluded=levels[1][keep],
    )


def frame_detections(frame: int, info: dict[str, Any], calib: Any, detector: Any,
                      ground_z: float, levels: tuple[np.ndarray, np.ndarray]) -> Any:
    """Simulated detections of one frame, kept in the camera view and the label range."""
    from flowmot import kitti

    dets = detector.detect(GroundTruthFrame.from_env(info, ground_z, truncated=levels[0],
                                                     occluded=levels[1]))
    if len(dets) == 0:
        return kitti.Detections.empty()
    _, visible = in_camera_view(dets.boxes, calib)
    visible &= np.linalg.norm(dets.boxes[:, :2], axis=1) <= LABEL_RANGE
    categories = [c for c, v in zip(dets.categories, visible, strict=True) if v]
    return kitti.Detections.from_lidar_boxes(frame, categories, dets.boxes[visible],
                                             dets.scores[visible], calib)
