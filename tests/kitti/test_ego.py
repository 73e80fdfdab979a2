"""Ego motion from labels (``flowmot.kitti.ego``) against known ego paths.

References: a drawn scene whose ego path is known exactly (static and moving objects in
the LiDAR frame); a simulated root whose oxts are the truth (dropped for the estimate);
the real train labels, where the static set's own residual is the check (no oxts there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti
from flowmot.boxes import transform_boxes
from flowmot.kitti import ego_from_boxes, ego_from_labels

REAL = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
        / "kitti-tracking-train-labels")


def _planar(x, y, yaw):
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    pose[:2, 3] = [x, y]
    return pose


def _drawn_sequence(rng, frames=40, n_static=6, n_moving=5):
    """Per frame ids and LiDAR boxes of parked and moving objects, and the true poses."""
    speed = 8.0 + np.cumsum(rng.normal(0, 0.3, frames))
    yaw = np.cumsum(np.where(np.arange(frames) > 15, 0.03, 0.0))
    x = np.cumsum(0.1 * speed * np.cos(yaw))
    y = np.cumsum(0.1 * speed * np.sin(yaw))
    poses = np.stack([_planar(a, b, c) for a, b, c in zip(x, y, yaw, strict=True)])
    static = np.column_stack([rng.uniform(0, 60, n_static), rng.choice([-6, 6], n_static),
                              np.full(n_static, -0.9), np.full((n_static, 3), [4.2, 1.8, 1.5]),
                              rng.uniform(-0.1, 0.1, n_static)])
    moving0 = np.column_stack([rng.uniform(0, 40, n_moving), rng.uniform(-3, 3, n_moving),
                               np.full(n_moving, -0.9), np.full((n_moving, 3), [4.2, 1.8, 1.5]),
                               np.zeros(n_moving)])
    v = rng.choice([-1, 1], n_moving) * rng.uniform(3, 12, n_moving)  # slow movers (under
    # REFINE_FLOOR_M a frame) cannot be told from label noise
    ids, boxes = [], []
    for f in range(frames):
        moving = moving0.copy()
        moving[:, 0] += v * 0.1 * f
        world = np.concatenate([static, moving])
        ids.append(np.arange(len(world)))
        boxes.append(transform_boxes(world, np.linalg.inv(poses[f])))
    return ids, boxes, poses


def _relative_errors(truth, estimate):
    rel_t = np.linalg.inv(truth[:-1]) @ truth[1:]
    rel_e = np.linalg.inv(estimate[:-1]) @ estimate[1:]
    err = np.linalg.inv(rel_t) @ rel_e
    return (np.linalg.norm(err[:, :3, 3], axis=1),
            np.degrees(np.abs(np.arctan2(err[:, 1, 0], err[:, 0, 0]))))


@pytest.mark.parametrize("seed", range(3))
def test_the_static_set_gives_the_drawn_ego_path(seed):
    ids, boxes, poses = _drawn_sequence(np.random.default_rng(seed))
    est = ego_from_boxes(ids, boxes)
    assert est.reliable.all() and (est.n_static[1:] >= 6).all()
    truth = np.linalg.inv(poses[0]) @ poses  # the estimate's world is frame 0
    t_err, h_err = _relative_errors(truth, est.poses_world_lidar)
    assert t_err.max() < 1e-6 and h_err.max() < 1e-6
    assert np.abs(est.poses_world_lidar[:, :3, 3] - truth[:, :3, 3]).max() < 1e-5


def test_too_few_static_objects_fall_back_to_constant_velocity():
    ids, boxes, poses = _drawn_sequence(np.random.default_rng(5), n_static=4, n_moving=0)
    gap = range(20, 25)  # only two parked cars seen there
    for f in gap:
        ids[f], boxes[f] = ids[f][:2], boxes[f][:2]
    est = ego_from_boxes(ids, boxes)
    flagged = np.flatnonzero(~est.reliable)
    assert set(flagged) == {20, 21, 22, 23, 24, 25}  # pairs into and out of the gap
    rel = np.linalg.inv(est.poses_world_lidar[:-1]) @ est.poses_world_lidar[1:]
    for f in flagged:  # the motion of the last reliable pair before the gap
        np.testing.assert_allclose(rel[f - 1], rel[18], atol=1e-9)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from flowmot.datasets import SimulationSettings, simulate_dataset

    roots = {}
    for env in ("two-way", "intersection"):
        root = tmp_path_factory.mktemp(env)
        simulate_dataset(root, SimulationSettings(env=env, sequences=1, frames=30,
                                                  lidar="vlp16", seed=4, val_fraction=0.0),
                         show_progress=False)
        roots[env] = root
    return roots


@pytest.mark.parametrize("env", ["two-way", "intersection"])
def test_simulated_roots_ego_path_within_5_cm_and_0_2_deg(simulated, env):
    root = simulated[env] / "training"
    calib = kitti.read_calib(root / "calib" / "0000.txt")
    truth = kitti.oxts_to_lidar_poses(kitti.read_oxts(root / "oxts" / "0000.txt"), calib)
    est = ego_from_labels(kitti.read_tracking(root / "label_02" / "0000.txt"), calib,
                          len(truth))  # the oxts are not used
    t_err, h_err = _relative_errors(truth, est.poses_world_lidar)
    assert np.mean((t_err <= 0.05) & (h_err <= 0.2)) >= 0.95, (t_err, h_err)


@pytest.mark.skipif(not REAL.is_dir(), reason="no real KITTI labels here")
def test_real_train_labels_static_set_residual_is_under_0_1_m():
    residuals, reliable = [], []
    for label in sorted((REAL / "label_02").glob("*.txt")):
        est = ego_from_labels(kitti.read_tracking(label), kitti.read_calib(REAL / "calib"
                                                                           / label.name))
        keep = est.reliable & np.isfinite(est.residual)
        residuals.append(est.residual[keep])
        reliable.append(est.reliable[1:].mean())
    assert len(residuals) == 10
    assert np.median(np.concatenate(residuals)) <= 0.1
    assert np.mean(reliable) >= 0.5  # most frames see three static objects or more
