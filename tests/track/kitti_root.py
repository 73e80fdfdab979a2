"""A tiny KITTI-layout root written with flowmot.kitti, for the `flowmot track` tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowmot.boxes import transform_boxes

DETECTIONS = "pointrcnn_Car_val"
GROUND_Z = -1.73  # [m] ground height in the LiDAR frame


def world_from_lidar(frames: int, ego_speed: float, ego_yaw_rate: float) -> np.ndarray:
    poses = np.tile(np.eye(4), (frames, 1, 1))
    yaw, pos = 0.0, np.zeros(2)
    for f in range(frames):
        c, s = np.cos(yaw), np.sin(yaw)
        poses[f, :2, :2] = [[c, -s], [s, c]]
        poses[f, :2, 3] = pos
        pos = pos + ego_speed * np.array([c, s])
        yaw += ego_yaw_rate
    return poses


def write_sequence(
    root: Path,
    seq: str,
    frames: int = 10,
    speeds: tuple[float, ...] = (1.0, 0.6, 1.4),
    ego_speed: float = 0.5,
    ego_yaw_rate: float = 0.01,
    skip_detection_frames: tuple[int, ...] = (),
    empty_bin_frames: tuple[int, ...] = (),
    missing_bin_frames: tuple[int, ...] = (),
    seed: int = 0,
) -> dict:
    """Cars driving ahead of a moving ego; returns the ground truth (LiDAR-frame boxes, ids)."""
    from flowmot import kitti

    rng = np.random.default_rng(seed)
    calib = kitti.default_calib()
    kitti.write_calib(kitti.calib_path(root, seq), calib)
    poses = world_from_lidar(frames, ego_speed, ego_yaw_rate)
    starts = np.array([[12.0, -3.0], [22.0, 3.5], [30.0, 0.0]])[: len(speeds)]
    heading = np.array([0.0, 0.05, -0.05])[: len(speeds)]
    size = [4.0, 1.8, 1.5]
    labels, detections, truth = [], [], {"boxes": [], "ids": []}
    for f in range(frames):
        centres = starts + np.array(speeds)[:, None] * f * np.c_[np.cos(heading), np.sin(heading)]
        n = len(speeds)
        world = np.c_[centres, np.full(n, GROUND_Z + 0.75), np.tile(size, (n, 1)), heading]
        boxes = transform_boxes(world, np.linalg.inv(poses[f]))
        ids = np.arange(1, len(speeds) + 1)
        truth["boxes"].append(boxes)
        truth["ids"].append(ids)
        labels.append(kitti.TrackingRows.from_lidar_boxes(f, ids, ["Car"] * len(ids), boxes, calib))
        if f not in skip_detection_frames:
            noisy = boxes + rng.normal(0, 0.05, boxes.shape) * [1, 1, 0.5, 0.5, 0.2, 0.2, 0.2]
            detections.append(kitti.Detections.from_lidar_boxes(
                f, "Car", noisy, rng.uniform(0.5, 3.0, len(ids)), calib))
        if f in missing_bin_frames:
            continue
        points = np.zeros((0, 4), np.float32)
        if f not in empty_bin_frames:
            points = _cloud(boxes, rng)
        kitti.write_velodyne(kitti.velodyne_path(root, seq, f), points)
    kitti.write_tracking(kitti.label_path(root, seq), kitti.TrackingRows.concat(labels))
    kitti.write_detections(kitti.detection_path(root, DETECTIONS, seq),
                           kitti.Detections.concat(detections))
    imu = poses @ calib.imu_to_velo
    kitti.write_oxts(kitti.oxts_path(root, seq), kitti.poses_to_oxts(imu, (49.0, 8.4, 110.0)))
    return truth


def _cloud(boxes: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    ground = np.c_[rng.uniform(2, 50, (1500, 1)), rng.uniform(-20, 20, (1500, 1)),
                   np.full((1500, 1), GROUND_Z) + rng.normal(0, 0.02, (1500, 1))]
    wall = np.c_[rng.uniform(0, 50, 400), np.full(400, 12.0), rng.uniform(-1.5, 1.0, 400)]
    parts = [ground, wall]
    for box in boxes:
        local = (rng.random((80, 3)) - 0.5) * box[3:6] * 0.95
        c, s = np.cos(box[6]), np.sin(box[6])
        parts.append(np.c_[box[0] + c * local[:, 0] - s * local[:, 1],
                           box[1] + s * local[:, 0] + c * local[:, 1], box[2] + local[:, 2]])
    xyz = np.concatenate(parts)
    return np.c_[xyz, rng.random(len(xyz))].astype(np.float32)


def write_root(root: Path, sequences: dict[str, dict]) -> dict[str, dict]:
    """Write several sequences (name -> keyword arguments) and the val split file."""
    from flowmot import kitti

    truth = {seq: write_sequence(root, seq, **kwargs) for seq, kwargs in sequences.items()}
    kitti.write_split_file(kitti.split_path(root, "val"), list(sequences))
    return truth
