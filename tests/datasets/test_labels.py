"""Label fields: truncation from the camera, occlusion from what the LiDAR sees."""

from __future__ import annotations

import numpy as np
import pytest

import lidar_sim
from flowmot import kitti
from flowmot.datasets.labels import occlusion_levels, truncation_levels, visible_fractions

SPEC = lidar_sim.get_lidar_spec("hdl64e").noiseless()
H = SPEC.mount_height


def _fractions(actors_world):
    """Visible fractions of every actor seen from a sensor at the origin (LiDAR frame)."""
    scene = lidar_sim.Scene(actors_world)
    pose = lidar_sim.sensor_pose(0.0, 0.0, 0.0, H)
    scan = lidar_sim.cast_scan(scene, SPEC, pose, rng=0)
    boxes = np.array([a.box for a in actors_world]) - np.array([0, 0, H, 0, 0, 0, 0])
    ids = np.array([a.actor_id for a in actors_world])
    ray_index = scan.azimuth_index.astype(np.int64) * SPEC.n_beams + scan.ring
    return visible_fractions(boxes, ids, SPEC.ray_directions(), SPEC.n_beams, scan.instance,
                             scan.range, ray_index)


def car(actor_id, x, y, yaw=0.0, length=4.2, height=1.55):
    return lidar_sim.Actor(actor_id, "Car", [x, y, height / 2, length, 1.8, height, yaw], "car")


def test_unoccluded_car_is_fully_visible():
    fractions, crossing = _fractions([car(1, 15.0, 0.0)])
    assert crossing[0] > 100
    assert fractions[0] == pytest.approx(1.0)
    assert occlusion_levels(fractions).tolist() == [0]


def test_car_behind_a_truck_is_largely_occluded_and_half_hidden_is_partly():
    truck = lidar_sim.Actor(1, "Truck", [10.0, 0.0, 1.6, 8.0, 2.5, 3.2, 0.0], "box")
    hidden = car(2, 25.0, 0.0)
    half = car(3, 25.0, -4.8)  # the truck hides y > -4.8 at 23 m: half of it peeks out
    fractions, _ = _fractions([truck, hidden, half])
    assert fractions[0] == pytest.approx(1.0)
    assert np.isnan(fractions[1]) or fractions[1] < 0.05
    assert 0.2 < fractions[2] < 0.8
    levels = occlusion_levels(fractions)
    assert levels[0] == 0 and levels[1] in (2, 3) and levels[2] in (1, 2)


def test_nothing_crosses_a_box_far_beyond_range():
    fractions, crossing = _fractions([car(1, 300.0, 0.0)])
    assert crossing[0] == 0 or np.isnan(fractions[0])
    assert occlusion_levels(np.array([np.nan])).tolist() == [3]


def test_truncation_levels():
    calib = kitti.default_calib()
    boxes = np.array([
        [20.0, 0.0, -0.9, 4.0, 1.8, 1.5, 0.0],   # straight ahead: inside the image
        [8.0, 7.6, -0.9, 4.0, 1.8, 1.5, 0.0],    # at the left image border
        [1.0, 6.0, -0.9, 4.0, 1.8, 1.5, 0.0],    # beside the camera, mostly behind it
    ])  # fmt: skip
    levels, fraction = truncation_levels(boxes, calib)
    assert levels.tolist()[0] == 0 and fraction[0] < 0.05
    assert levels[1] in (1, 2) and 0.05 < fraction[1] < 0.95
    assert levels[2] == 2
