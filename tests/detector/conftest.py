"""Small synthetic label roots and models for the detector tests (nothing downloaded)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from flowmot import kitti
from flowmot.detector.model import N_RANGE, CategoryModel, DetectorModel


def lane_tracks(n_tracks: int, n_frames: int, seed: int = 0):
    """Cars on lanes 6 m apart, 8-75 m ahead, moving slowly: (frame, track, boxes_lidar)."""
    rng = np.random.default_rng(seed)
    frame = np.repeat(np.arange(n_frames), n_tracks)
    track = np.tile(np.arange(n_tracks), n_frames)
    boxes = np.zeros((len(frame), 7))
    x0 = rng.uniform(8, 75, n_tracks)
    boxes[:, 0] = x0[track] + 0.02 * frame * np.where(track % 2, 1, -1)
    boxes[:, 1] = 6.0 * (track % 5 - 2)
    boxes[:, 2] = -0.9
    boxes[:, 3:6] = (4.0, 1.8, 1.6)
    return frame, track, boxes


def simple_model(**overrides) -> CategoryModel:
    """A Car model with round numbers (tests override what they probe)."""
    base = CategoryModel(
        logit_range=(2.5,) * N_RANGE, logit_occlusion=(0.0, -1.0, -2.0, -3.0),
        logit_truncation=(0.0, -0.5, -1.0), miss_stickiness=(0.5, 0.5),
        sigma_radial=(0.15,) * N_RANGE, sigma_lateral=(0.08,) * N_RANGE,
        phi_radial=0.7, phi_lateral=0.5, size_bias_std=0.03, size_noise_std=0.03,
        phi_size=0.6, z_std=0.05, yaw_std=0.05, flip_prob=0.0, fp_transient_rate=1.0,
        ghost_birth_rate=0.3, ghost_survival=0.8, ghost_jitter=0.1, fp_range=(5.0, 50.0),
        score_tp=(8.0, 3.0), score_fp=(1.5, 2.5))
    return replace(base, **overrides)


def write_label_root(root: Path, n_tracks: int = 6, n_frames: int = 30, seed: int = 0,
                     sequences: tuple[str, ...] = ("0000",)) -> Path:
    """A bare label root (``label_02/`` and ``calib/`` directly under it, no LiDAR)."""
    calib = kitti.default_calib()
    for k, seq in enumerate(sequences):
        frame, track, boxes = lane_tracks(n_tracks, n_frames, seed + k)
        occluded = (track % 3).astype(np.int64)
        rows = kitti.TrackingRows.from_lidar_boxes(frame, track, ["Car"] * len(frame), boxes,
                                                   calib, occluded=occluded)
        kitti.write_tracking(root / "label_02" / f"{seq}.txt", rows)
        kitti.write_calib(root / "calib" / f"{seq}.txt", calib)
    return root


def model_of(category_model: CategoryModel, name: str = "toy") -> DetectorModel:
    return DetectorModel(name, {"Car": category_model})
