import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lidar_sim import Actor, LidarSimError, Scene, barrier_segments, cast_scan, get_lidar_spec
from lidar_sim import scene_flow as flow_fn

from ._geom import box_local, box_surface_distance, pose, to_world

HDL = get_lidar_spec("hdl64e").noiseless()


def states(yaw_change=0.5, shape="box"):
    a0 = [
        Actor(1, "Car", [12.0, 3.0, 0.75, 4.5, 1.9, 1.5, 0.2], shape),
        Actor(2, "Truck", [-15.0, -4.0, 1.5, 10.0, 2.5, 3.0, -0.1], shape),
        Actor(3, "Car", [5.0, -9.0, 0.75, 4.0, 1.8, 1.5, 1.0], shape),  # rotates
    ]
    a1 = [
        Actor(1, "Car", [14.3, 3.2, 0.75, 4.5, 1.9, 1.5, 0.25], shape),
        Actor(2, "Truck", [-13.1, -4.1, 1.5, 10.0, 2.5, 3.0, -0.12], shape),
        Actor(3, "Car", [5.6, -8.1, 0.8, 4.0, 1.8, 1.5, 1.0 + yaw_change], shape),
    ]
    bars = barrier_segments([[-80, -14], [80, -14]])
    return Scene(a0, 0.0, bars), Scene(a1, 0.0, bars)


POSE_T = pose(100.0, 20.0, 1.73, 0.05)
POSE_T1 = pose(102.4, 20.3, 1.73, 0.12)


def shifted(scene, dxy):
    def mv(a):
        return Actor(a.actor_id, a.category, a.box + np.r_[dxy, 0, 0, 0, 0, 0], a.shape)

    return Scene([mv(a) for a in scene.actors], scene.ground_z, [mv(b) for b in scene.structures])


@pytest.fixture(scope="module")
def case():
    s0, s1 = states()
    s0, s1 = shifted(s0, [100.0, 20.0]), shifted(s1, [100.0, 20.0])
    scan = cast_scan(s0, HDL, POSE_T, rng=0)
    return s0, s1, scan


def test_actor_points_land_on_next_box_surface(case):
    s0, s1, scan = case
    flow = flow_fn(scan, s0, s1, POSE_T, POSE_T1)
    assert flow.shape == (len(scan), 3) and flow.dtype == np.float32
    p1_world = to_world(POSE_T1, scan.points[:, :3].astype(np.float64) + flow)
    for a in s1.actors:
        m = scan.instance == a.actor_id
        assert m.sum() > 50
        assert np.abs(box_surface_distance(a.box, p1_world[m])).max() < 1e-4
        # the same box-local point at both times (rigid motion incl. yaw change)
        q0 = box_local(s0.get(a.actor_id).box, to_world(POSE_T, scan.points[m, :3]))
        q1 = box_local(a.box, p1_world[m])
        assert np.abs(q0 - q1).max() < 1e-4


def test_rotation_is_honoured(case):
    s0, s1, scan = case
    m = scan.instance == 3
    flow = flow_fn(scan, s0, s1, POSE_T, POSE_T1, compensate_ego=True)[m]
    # a yaw change makes the flow vary across the actor; a pure translation would not
    assert np.ptp(flow[:, :2], axis=0).max() > 0.5
    # translation-only motion would leave the points off the rotated box
    q = to_world(POSE_T, scan.points[m, :3]) + (s1.get(3).box[:3] - s0.get(3).box[:3])
    assert np.abs(box_surface_distance(s1.get(3).box, q)).max() > 0.1


def test_static_points_move_by_ego_motion_exactly(case):
    s0, s1, scan = case
    flow = flow_fn(scan, s0, s1, POSE_T, POSE_T1)
    static = scan.instance == -1
    assert static.sum() > 10_000 and (static & ~scan.ground).sum() > 100
    ego = np.linalg.inv(POSE_T1) @ POSE_T
    p = scan.points[static, :3].astype(np.float64)
    expected = p @ ego[:3, :3].T + ego[:3, 3]
    assert np.abs(p + flow[static] - expected).max() < 2e-5  # float32 output rounding
    comp = flow_fn(scan, s0, s1, POSE_T, POSE_T1, compensate_ego=True)
    assert np.abs(comp[static]).max() < 1e-5


def test_compensated_flow_is_object_motion_in_frame_t_axes(case):
    s0, s1, scan = case
    comp = flow_fn(scan, s0, s1, POSE_T, POSE_T1, compensate_ego=True)
    m = scan.instance == 1
    p1_world = to_world(POSE_T, scan.points[m, :3].astype(np.float64) + comp[m])
    assert np.abs(box_surface_distance(s1.get(1).box, p1_world)).max() < 1e-4


def test_missing_actor_falls_back_to_static(case):
    s0, s1, scan = case
    s1_minus = Scene([a for a in s1.actors if a.actor_id != 2], 0.0, s1.structures)
    flow, valid = flow_fn(scan, s0, s1_minus, POSE_T, POSE_T1, return_valid=True)
    m = scan.instance == 2
    assert not valid[m].any() and valid[~m].all()
    static_flow = flow_fn(scan, s0, s0, POSE_T, POSE_T1)
    assert np.array_equal(flow[m], static_flow[m]) and np.isfinite(flow).all()


def test_points_of_unknown_actor_raise(case):
    s0, s1, scan = case
    with pytest.raises(LidarSimError, match="actor 1"):
        flow_fn(scan, Scene([a for a in s0.actors if a.actor_id != 1]), s1, POSE_T, POSE_T1)
    with pytest.raises(LidarSimError):
        flow_fn(scan, s0, s1, np.eye(3), POSE_T1)


def test_empty_scan_flow():
    empty = cast_scan(Scene(ground_z=None), HDL, np.eye(4), rng=0)
    f = flow_fn(empty, Scene(), Scene(), np.eye(4), POSE_T1)
    assert f.shape == (0, 3) and f.dtype == np.float32


@settings(max_examples=15, deadline=None)
@given(
    dx=st.floats(-3, 3), dy=st.floats(-3, 3), dyaw=st.floats(-0.5, 0.5),
    ex=st.floats(-3, 3), eyaw=st.floats(-0.3, 0.3),
)  # fmt: skip
def test_flow_property_random_motions(dx, dy, dyaw, ex, eyaw):
    spec = get_lidar_spec("vlp16").noiseless()
    a0 = Actor(7, "Car", [9.0, 2.0, 0.75, 4.5, 1.9, 1.5, 0.4], "car")
    a1 = Actor(7, "Car", [9.0 + dx, 2.0 + dy, 0.75, 4.5, 1.9, 1.5, 0.4 + dyaw], "car")
    p0, p1 = pose(0, 0, 1.73, 0), pose(ex, 0.5, 1.73, eyaw)
    scan = cast_scan(Scene([a0]), spec, p0, rng=0)
    flow = flow_fn(scan, Scene([a0]), Scene([a1]), p0, p1)
    m = scan.instance == 7
    assert m.sum() > 20
    q0 = box_local(a0.box, to_world(p0, scan.points[m, :3]))
    q1 = box_local(a1.box, to_world(p1, scan.points[m, :3].astype(np.float64) + flow[m]))
    assert np.abs(q0 - q1).max() < 1e-4
