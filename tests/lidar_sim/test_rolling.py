import numpy as np
import pytest

from lidar_sim import LidarSimError, LidarSpec, cast_scan, cast_scan_rolling, scene_flow

from ._geom import box_surface_distance, pose, slab_first_hit, to_world
from .test_flow import HDL, shifted, states

# Ego: 2.4 m and +0.07 rad yaw per 0.1 s; yaw-only poses, so the sensor pose at a firing
# time is simply (x, y, yaw) interpolated linearly -- the test's independent reference.
EGO_T = np.array([100.0, 20.0, 0.05])
EGO_T1 = np.array([102.4, 20.3, 0.12])


def pose_at(frac):
    x, y, yaw = EGO_T + frac * (EGO_T1 - EGO_T)
    return pose(x, y, 1.73, yaw)


def box_at(a0, a1, frac):
    return a0.box + frac * (a1.box - a0.box)


@pytest.fixture(scope="module")
def case():
    s0, s1 = states()
    s0, s1 = shifted(s0, [100.0, 20.0]), shifted(s1, [100.0, 20.0])
    scan = cast_scan_rolling(s0, s1, HDL, pose_at(0.0), pose_at(1.0), rng=0)
    return s0, s1, scan


def test_without_motion_equals_the_plain_scan(case):
    s0, _, _ = case
    plain = cast_scan(s0, HDL, pose_at(0.0), rng=0)
    still = cast_scan_rolling(s0, s0, HDL, pose_at(0.0), pose_at(0.0), rng=0)
    assert np.array_equal(plain.instance, still.instance)
    assert np.abs(plain.points - still.points).max() < 1e-4
    assert np.abs(still.deskewed - still.points[:, :3]).max() < 1e-4
    assert plain.deskewed is None


def test_points_lie_on_surfaces_at_their_firing_time(case):
    s0, s1, scan = case
    frac = scan.time_offset.astype(np.float64) / HDL.period
    assert frac.min() < -0.49 and frac.max() > 0.49
    # every point, put in the world with the sensor pose of its own firing time
    steps = np.unique(scan.azimuth_index)
    world = np.empty((len(scan), 3))
    for s in steps:
        m = scan.azimuth_index == s
        world[m] = to_world(pose_at(frac[m][0]), scan.points[m, :3])
    assert np.abs(world[scan.ground, 2]).max() < 1e-4
    for a0 in s0.actors:
        m = np.flatnonzero(scan.instance == a0.actor_id)
        assert len(m) > 50
        a1 = s1.get(a0.actor_id)
        d = [box_surface_distance(box_at(a0, a1, frac[i]), world[i : i + 1])[0] for i in m[::7]]
        assert np.abs(d).max() < 1e-4


def test_deskewed_points_lie_on_reference_surfaces(case):
    s0, _, scan = case
    w = to_world(pose_at(0.0), scan.deskewed)
    assert np.abs(w[scan.ground, 2]).max() < 1e-4
    for a in s0.actors:
        m = scan.instance == a.actor_id
        assert np.abs(box_surface_distance(a.box, w[m])).max() < 1e-4
    # the distortion is real: up to ~half a frame of ego motion
    assert np.abs(scan.deskewed - scan.points[:, :3]).max() > 1.0


def test_labels_match_brute_force_at_firing_times(case):
    s0, s1, scan = case
    spec = HDL
    dirs = spec.ray_directions().reshape(spec.azimuth_steps, spec.n_beams, 3)
    frac_steps = spec.time_offsets() / spec.period
    ids = [a.actor_id for a in s0.actors] + [-1] * len(s0.structures)
    checked = 0
    for step in range(0, spec.azimuth_steps, 97):
        f = frac_steps[step]
        sp = pose_at(f)
        boxes = [box_at(a, s1.get(a.actor_id), f) for a in s0.actors]
        boxes += [b.box for b in s0.structures]
        t_ref, lab = slab_first_hit(sp[:3, 3], dirs[step] @ sp[:3, :3].T, boxes, ground_z=0.0)
        ok = (t_ref >= spec.min_range) & (t_ref <= spec.max_range)
        m = scan.azimuth_index == step
        assert np.array_equal(scan.ring[m], np.flatnonzero(ok))
        inst_ref = np.array([ids[k] if k >= 0 else -1 for k in lab[ok]])
        assert np.array_equal(scan.instance[m], inst_ref)
        assert np.allclose(scan.range[m], t_ref[ok], atol=1e-4)
        checked += m.sum()
    assert checked > 1000


def test_flow_of_a_rolling_scan_lands_on_the_next_state(case):
    s0, s1, scan = case
    flow = scene_flow(scan, s0, s1, pose_at(0.0), pose_at(1.0))
    p1 = to_world(pose_at(1.0), scan.points[:, :3].astype(np.float64) + flow)
    for a in s1.actors:
        m = scan.instance == a.actor_id
        assert np.abs(box_surface_distance(a.box, p1[m])).max() < 1e-4
    static = scan.instance == -1
    expected = to_world(pose_at(0.0), scan.deskewed[static])
    assert np.abs(p1[static] - expected).max() < 1e-4


def test_rolling_bad_input():
    s0, s1 = states()
    with pytest.raises(LidarSimError):
        cast_scan_rolling(s0, s1, HDL, np.eye(4), np.eye(4), rng=0, dt=0.0)
    with pytest.raises(LidarSimError):
        cast_scan_rolling(s0, None, HDL, np.eye(4), np.eye(4), rng=0)
    spec = LidarSpec("t", (0.0,), 90, range_noise_sigma=0.0)
    from lidar_sim import Scene

    empty = cast_scan_rolling(Scene(ground_z=None), Scene(), spec, np.eye(4), np.eye(4), rng=0)
    assert len(empty) == 0 and empty.deskewed.shape == (0, 3)
