"""Frames: highway-env's left-handed plane -> the right-handed LiDAR frame.

highway-env measures +y to the right of travel (LANE_RIGHT increments the
lane id, reference §1). These tests place vehicles by highway-env's own lane
semantics and check where the env reports them.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle

import envs  # noqa: F401
from envs.traffic import hw_to_world_xy, hw_to_world_yaw
from flowmot.boxes import points_in_boxes

QUIET = {
    "lidar": "vlp16", "lidar_noise": False, "ego_controller": "constant",
    "parked_vehicles": False, "guard_rails": False, "pedestrians": 0, "cyclists": 0,
    "crossing_pedestrians": 0, "traffic": {"vehicles_count": 1, "initial_lane_id": 1},
    "terrain_roughness": 0.0, "terrain_undulation": 0.0, "terrain_verge": 0.0,  # flat
}  # fmt: skip


def _quiet_env(**extra):
    env = gym.make("flowmot/HighwayLidar-v0", config={**QUIET, **extra})
    env.reset(seed=0)
    return env, env.unwrapped


def _place(u, lane_id: int, ahead: float, speed: float, heading: float = 0.0) -> Vehicle:
    """Replace the NPCs by one plain kinematic vehicle (constant speed and heading)."""
    road, ego = u.traffic.road, u.traffic.vehicle
    lane = road.network.get_lane(("0", "1", lane_id))
    s_ego, _ = lane.local_coordinates(ego.position)
    other = Vehicle(road, lane.position(s_ego + ahead, 0.0), heading=heading, speed=speed)
    road.vehicles[:] = [ego, other]
    u.world.adopt_vehicles(road.vehicles, ego)
    return other


def _box_of(info, vehicle, u):
    index = np.flatnonzero(info["track_ids"] == u.world.track_id(vehicle))
    assert len(index) == 1
    return info["boxes"][index[0]]


def test_conversion_flips_y_and_heading():
    np.testing.assert_allclose(hw_to_world_xy(np.array([3.0, 4.0])), [3.0, -4.0])
    assert hw_to_world_yaw(0.3) == pytest.approx(-0.3)
    assert hw_to_world_yaw(np.pi) == pytest.approx(-np.pi)  # wrapped to [-pi, pi)


def test_car_ahead_at_known_relative_speed():
    env, u = _quiet_env()
    ego = u.traffic.vehicle
    ego_speed = float(ego.speed)
    other = _place(u, lane_id=1, ahead=20.0, speed=ego_speed + 3.0)
    for _ in range(10):  # 1 s at 10 Hz
        env.step(1)
        info = env.unwrapped.labels()
    box = _box_of(info, other, u)
    np.testing.assert_allclose(box[:2], [20.0 + 3.0, 0.0], atol=1e-6)
    assert box[6] == pytest.approx(0.0, abs=1e-9)
    assert box[2] - box[5] / 2 == pytest.approx(-u.lidar.mount_height)  # stands on the ground
    # relative to the ego: (3 m/s forward) seen as world motion in LiDAR axes
    np.testing.assert_allclose(info["velocities"][info["track_ids"] == u.world.track_id(other)],
                               [[ego_speed + 3.0, 0.0, 0.0]], atol=1e-9)
    # the scan agrees: the car's points lie in its box, behind its front face
    pts = info["lidar"]["points"][info["lidar"]["instance"] == u.world.track_id(other)]
    assert len(pts) > 20
    grown = box + np.array([0, 0, 0, 1e-3, 1e-3, 1e-3, 0])  # float32 points on the faces
    assert (points_in_boxes(pts[:, :3], grown[None]) == 0).all()
    assert pts[:, 0].min() == pytest.approx(box[0] - box[3] / 2, abs=0.3)


def test_vehicle_in_the_left_lane_has_positive_y():
    env, u = _quiet_env()
    left = _place(u, lane_id=0, ahead=10.0, speed=float(u.traffic.vehicle.speed))
    env.step(1)
    info = env.unwrapped.labels()
    box = _box_of(info, left, u)
    assert box[1] == pytest.approx(4.0, abs=1e-6)  # lanes are 4 m apart
    pts = info["lidar"]["points"][info["lidar"]["instance"] == u.world.track_id(left)]
    assert len(pts) > 10 and (pts[:, 1] > 2.0).all()


def test_vehicle_in_the_right_lane_has_negative_y_and_right_turn_negative_yaw():
    env, u = _quiet_env()
    right = _place(u, lane_id=2, ahead=15.0, speed=float(u.traffic.vehicle.speed), heading=0.2)
    env.step(1)
    info = env.unwrapped.labels()
    box = _box_of(info, right, u)
    assert box[1] < -3.0
    assert box[6] == pytest.approx(-0.2, abs=1e-9)  # clockwise in highway-env = right turn


def test_ego_pose_is_right_handed_and_follows_the_ego():
    env, u = _quiet_env()
    env.step(1)
    info = env.unwrapped.labels()
    pose = info["ego_pose"]
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    ego = u.traffic.vehicle
    np.testing.assert_allclose(pose[:2, 3], [ego.position[0], -ego.position[1]], atol=1e-9)
    assert pose[2, 3] == pytest.approx(u.lidar.mount_height)


def test_lidar_frame_boxes_are_world_boxes_seen_from_the_sensor():
    env = gym.make("flowmot/MergeLidar-v0", config={"lidar": "vlp16", "terrain_roughness": 0.0,
                                                    "terrain_undulation": 0.0})
    env.reset(seed=2)
    info = env.unwrapped.labels()
    u = env.unwrapped
    objects = u.world.objects(u.traffic.road.vehicles, u.traffic.vehicle)
    pose = info["ego_pose"]
    for box, tid in zip(info["boxes"], info["track_ids"], strict=True):
        world = objects.boxes_world[objects.track_ids == tid][0]
        centre = pose[:3, :3] @ box[:3] + pose[:3, 3]
        np.testing.assert_allclose(centre, world[:3], atol=1e-9)
        yaw_world = np.arctan2(pose[1, 0], pose[0, 0]) + box[6]
        assert np.cos(yaw_world - world[6]) == pytest.approx(1.0)


def test_simulation_frequency_property():
    from hypothesis import given
    from hypothesis import strategies as st

    from envs.config import simulation_frequency

    @given(st.sampled_from([0.5, 1, 2, 2.5, 3, 4, 5, 6, 7.5, 10, 12, 15, 20, 25, 30]))
    def check(rate):
        sim, substeps = simulation_frequency(rate, 10.0)
        assert sim >= 10.0 - 1e-9 and int(sim // rate) == substeps
        assert sim / rate == pytest.approx(substeps)
        assert substeps == 1 or rate * (substeps - 1) < 10.0  # the smallest such multiple

    check()


def test_lidar_frame_matches_the_reference_formula():
    """Reference §1: relative to the ego (xe, ye, he) in highway-env's plane,
    x = cos(he) dx + sin(he) dy, y = -(-sin(he) dx + cos(he) dy), yaw = -(h - he)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from flowmot.boxes import transform_boxes
    from lidar_sim import sensor_pose

    coord = st.floats(-500, 500)
    angle = st.floats(-np.pi, np.pi)

    @settings(max_examples=200, deadline=None)
    @given(coord, coord, angle, coord, coord, angle)
    def check(xe, ye, he, xv, yv, hv):
        # world boxes as the env builds them (envs.traffic conversion), seen from the LiDAR
        ex, ey = hw_to_world_xy(np.array([xe, ye]))
        vx, vy = hw_to_world_xy(np.array([xv, yv]))
        pose = sensor_pose(ex, ey, hw_to_world_yaw(he), 1.73)
        box_world = np.array([[vx, vy, 0.8, 4.0, 1.8, 1.6, hw_to_world_yaw(hv)]])
        box = transform_boxes(box_world, np.linalg.inv(pose))[0]
        dx, dy = xv - xe, yv - ye
        expected_x = np.cos(he) * dx + np.sin(he) * dy
        expected_y = -(-np.sin(he) * dx + np.cos(he) * dy)
        np.testing.assert_allclose(box[:2], [expected_x, expected_y], atol=1e-7)
        assert np.cos(box[6] - (-(hv - he))) == pytest.approx(1.0, abs=1e-9)

    check()
