import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from lidar_sim import (
    SHAPES,
    Actor,
    LidarSimError,
    LidarSpec,
    Scene,
    barrier_segments,
    cast_scan,
    get_lidar_spec,
)

from ._geom import box_surface_distance, pose, slab_first_hit, to_world

HDL = get_lidar_spec("hdl64e").noiseless()


def random_scene(seed, n=12, shapes=("box",)):
    rng = np.random.default_rng(seed)
    actors = []
    for i in range(n):
        l, w, h = rng.uniform(3.5, 5.0), rng.uniform(1.6, 2.1), rng.uniform(1.3, 1.9)
        xy = rng.uniform(-40, 40, 2)
        while np.hypot(*xy) < 6:
            xy = rng.uniform(-40, 40, 2)
        box = [xy[0], xy[1], h / 2, l, w, h, rng.uniform(-np.pi, np.pi)]
        actors.append(Actor(10 + i, "Car", box, shape=shapes[i % len(shapes)]))
    bars = barrier_segments([[-60, -45], [60, -45]]) + barrier_segments([[-60, 45], [60, 45]])
    return Scene(actors, ground_z=0.0, structures=bars)


def test_box_face_straight_ahead_at_10m():
    spec = LidarSpec("flat", (4.0, 2.0, 0.0, -2.0, -4.0), 720, min_range=0.5, max_range=50.0,
                     range_noise_sigma=0.0)  # fmt: skip
    wall = Actor(1, "Car", [10.0 + 0.5, 0.0, 1.73, 1.0, 20.0, 6.0, 0.0])
    scan = cast_scan(Scene([wall], ground_z=None), spec, pose(0, 0, 1.73, 0), rng=0)
    ahead = (scan.azimuth_index == 360) & (scan.ring == 2)
    assert ahead.sum() == 1
    assert scan.range[ahead][0] == pytest.approx(10.0, abs=1e-4)
    assert np.allclose(scan.points[ahead, :3], [[10.0, 0.0, 0.0]], atol=1e-4)
    face = np.abs(scan.points[:, 0] - 10.0) < 1e-3
    assert face.sum() > 100
    # every return on the face: range = 10 / (cos(el) cos(az)) analytically
    el = np.deg2rad(np.asarray(spec.elevations_deg))[scan.ring[face]]
    az = spec.azimuths_rad()[scan.azimuth_index[face]]
    assert np.allclose(scan.range[face], 10.0 / (np.cos(el) * np.cos(az)), atol=1e-4)
    assert np.all(scan.instance == 1) and not scan.ground.any()


def test_every_ray_hits_inside_a_room_counts_match_spec():
    spec = LidarSpec("t", tuple(np.linspace(10, -30, 16)), 360, range_noise_sigma=0.0)
    room = Actor(4, "Car", [0, 0, 0, 60, 50, 40, 0.3])
    scan = cast_scan(Scene([room], ground_z=None), spec, pose(1, 2, 3, 0.7), rng=0)
    assert len(scan) == spec.n_rays
    assert scan.sensor_inside == (4,)
    pairs = scan.azimuth_index.astype(np.int64) * spec.n_beams + scan.ring
    assert np.array_equal(np.sort(pairs), np.arange(spec.n_rays))
    assert np.bincount(scan.ring).tolist() == [360] * 16
    assert np.bincount(scan.azimuth_index).tolist() == [16] * 360


def test_ranges_respect_limits_with_noise():
    spec = get_lidar_spec("vlp16")
    near = Actor(1, "Car", [1.2, 0, 0.75, 0.4, 0.4, 1.5, 0])  # partly closer than min_range
    scene = Scene([near] + list(random_scene(3).actors), ground_z=0.0)
    scan = cast_scan(scene, spec, pose(0, 0, 1.73, 0), rng=1)
    r = np.linalg.norm(scan.points[:, :3].astype(np.float64), axis=1)
    assert len(scan) > 1000
    assert r.min() >= spec.min_range - 1e-4 and r.max() <= spec.max_range + 1e-4
    assert np.allclose(r, scan.range, atol=1e-4)
    assert np.all((scan.points[:, 3] >= 0) & (scan.points[:, 3] <= 1))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_labelled_points_lie_on_their_box_surface(seed):
    scene = random_scene(seed)
    sp = pose(3.0, -1.0, 1.73, 0.4)
    scan = cast_scan(scene, HDL, sp, rng=seed)
    pw = to_world(sp, scan.points[:, :3])
    labelled = scan.instance >= 0
    assert labelled.sum() > 500
    for a in scene.actors:
        m = scan.instance == a.actor_id
        if m.any():
            assert np.abs(box_surface_distance(a.box, pw[m])).max() < 1e-4
    assert np.abs(pw[scan.ground, 2]).max() < 1e-4
    rest = ~labelled & ~scan.ground
    assert rest.sum() > 100  # barrier returns
    d = np.min([np.abs(box_surface_distance(b.box, pw[rest])) for b in scene.structures], axis=0)
    assert d.max() < 1e-4


def test_labels_and_ranges_match_brute_force_slab_reference():
    scene = random_scene(7)
    spec = LidarSpec("t", tuple(np.linspace(2, -24.8, 32)), 500, max_range=120.0,
                     range_noise_sigma=0.0)  # fmt: skip
    sp = pose(0.5, 0.2, 1.73, -0.3)
    scan = cast_scan(scene, spec, sp, rng=0)
    dirs_w = spec.ray_directions() @ sp[:3, :3].T
    boxes = [a.box for a in scene.actors] + [b.box for b in scene.structures]
    t_ref, lab_ref = slab_first_hit(sp[:3, 3], dirs_w, boxes, ground_z=0.0)
    ok = (t_ref >= spec.min_range) & (t_ref <= spec.max_range)
    ids = np.array([a.actor_id for a in scene.actors] + [-1] * len(scene.structures))
    inst_ref = np.where(lab_ref >= 0, ids[np.maximum(lab_ref, 0)], -1)[ok]
    ray = scan.azimuth_index.astype(np.int64) * spec.n_beams + scan.ring
    assert np.array_equal(ray, np.flatnonzero(ok))
    agree = scan.instance == inst_ref
    assert agree.mean() > 0.999  # rays grazing an edge may differ
    assert np.array_equal(scan.ground[agree], (lab_ref[ok] == -2)[agree])
    assert np.allclose(scan.range[agree], t_ref[ok][agree], atol=1e-4)


def test_all_shapes_stay_inside_box():
    scene = random_scene(4, shapes=SHAPES)
    sp = pose(0, 0, 1.73, 0)
    scan = cast_scan(scene, HDL, sp, rng=0)
    pw = to_world(sp, scan.points[:, :3])
    n = 0
    for a in scene.actors:
        m = scan.instance == a.actor_id
        n += m.sum()
        if m.any():
            assert box_surface_distance(a.box, pw[m]).max() < 1e-4
    assert n > 500


def test_excluded_ego_never_appears():
    ego = Actor(0, "Car", [0, 0, 0.75, 4.5, 1.8, 1.5, 0])
    scene = Scene([ego, *random_scene(1).actors])
    sp = pose(0, 0, 1.73, 0)
    with_ego = cast_scan(scene, HDL, sp, rng=0)
    assert (with_ego.instance == 0).sum() > 1000  # the roof, seen from 0.23 m above
    without = cast_scan(scene, HDL, sp, rng=0, exclude_ids=[0])
    assert not (without.instance == 0).any()
    assert without.sensor_inside == ()


def test_far_world_coordinates_give_the_same_scan():
    scene = random_scene(5)
    shift = np.array([9800.0, -3000.0, 0.0])
    moved = Scene(
        [Actor(a.actor_id, a.category, a.box + np.r_[shift, 0, 0, 0, 0]) for a in scene.actors],
        ground_z=0.0,
    )
    a = cast_scan(Scene(scene.actors), HDL, pose(0, 0, 1.73, 0.2), rng=0)
    b = cast_scan(moved, HDL, pose(*shift[:2], 1.73, 0.2), rng=0)
    assert len(a) == len(b)
    assert np.array_equal(a.instance, b.instance)
    assert np.abs(a.points - b.points).max() < 1e-4


def test_determinism_and_noise():
    scene = random_scene(2)
    spec = get_lidar_spec("hdl64e-ideal").__class__(
        **{**get_lidar_spec("hdl64e-ideal").__dict__, "dropout_prob": 0.05}
    )
    sp = pose(0, 0, 1.73, 0)
    a = cast_scan(scene, spec, sp, rng=np.random.default_rng(42))
    b = cast_scan(scene, spec, sp, rng=np.random.default_rng(42))
    c = cast_scan(scene, spec, sp, rng=np.random.default_rng(43))
    assert a.points.tobytes() == b.points.tobytes()
    assert a.instance.tobytes() == b.instance.tobytes()
    assert a.points.tobytes() != c.points.tobytes()
    exact = cast_scan(scene, get_lidar_spec("hdl64e-ideal").noiseless(), sp, rng=0)
    assert 0.93 < len(a) / len(exact) < 0.97  # 5% dropout


def test_per_beam_dropout():
    base = get_lidar_spec("vlp16").noiseless()
    drop = [0.0] * 16
    drop[9] = 1.0
    spec = LidarSpec(**{**base.__dict__, "dropout_prob": tuple(drop)})
    scan = cast_scan(Scene(), spec, pose(0, 0, 1.73, 0), rng=0)
    assert len(scan) > 0 and not (scan.ring == 9).any() and (scan.ring == 10).any()


def test_intensity_model():
    spec = LidarSpec("flat", (0.0,), 3600, range_noise_sigma=0.0)
    wall = Actor(1, "Car", [10.5, 0.0, 0.0, 1.0, 40.0, 6.0, 0.0], reflectance=0.7)
    scan = cast_scan(Scene([wall], ground_z=None), spec, pose(0, 0, 0, 0), rng=0)
    ahead = scan.azimuth_index == 1800
    assert scan.points[ahead, 3][0] == pytest.approx(0.7, abs=1e-6)
    cos_inc = 10.0 / scan.range.astype(np.float64)
    assert np.allclose(scan.points[:, 3], 0.7 * cos_inc, atol=1e-5)


def test_empty_scenes():
    empty = cast_scan(Scene(ground_z=None), HDL, pose(0, 0, 1.73, 0), rng=0)
    assert len(empty) == 0 and empty.points.shape == (0, 4) and empty.points.dtype == np.float32
    assert empty.instance.dtype == np.int32 and empty.ground.dtype == bool
    ground = cast_scan(Scene(), HDL, pose(0, 0, 1.73, 0), rng=0)
    assert len(ground) > 50_000 and ground.ground.all() and (ground.instance == -1).all()
    assert np.abs(ground.points[:, 2] + 1.73).max() < 1e-4


@pytest.mark.parametrize(
    "bad", [np.eye(3), np.full((4, 4), np.nan), np.diag([1.0, 1.0, -1.0, 1.0]), 2 * np.eye(4)]
)
def test_bad_pose(bad):
    with pytest.raises(LidarSimError):
        cast_scan(Scene(), HDL, bad, rng=0)


def test_bad_arguments():
    with pytest.raises(LidarSimError):
        cast_scan(Scene(), HDL, np.eye(4), rng="seed")
    with pytest.raises(LidarSimError):
        cast_scan([], HDL, np.eye(4), rng=0)
    with pytest.raises(LidarSimError):
        cast_scan(Scene(), "hdl64e", np.eye(4), rng=0)


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-30, 30), y=st.floats(-30, 30), yaw=st.floats(-np.pi, np.pi),
    l=st.floats(0.5, 12), w=st.floats(0.5, 4), h=st.floats(0.5, 4),
    sensor_yaw=st.floats(-np.pi, np.pi), sensor_z=st.floats(0.3, 3.0),
)  # fmt: skip
def test_random_box_matches_slab_reference(x, y, yaw, l, w, h, sensor_yaw, sensor_z):
    box = np.array([x, y, h / 2, l, w, h, yaw])
    sp = pose(0.0, 0.0, sensor_z, sensor_yaw)
    assume(box_surface_distance(box, sp[None, :3, 3])[0] > 0.05)  # sensor outside the box
    spec = LidarSpec("t", tuple(np.linspace(10, -30, 12)), 180, range_noise_sigma=0.0)
    scan = cast_scan(Scene([Actor(3, "Car", box)]), spec, sp, rng=0)
    t_ref, lab = slab_first_hit(sp[:3, 3], spec.ray_directions() @ sp[:3, :3].T, [box], 0.0)
    ok = (t_ref >= spec.min_range) & (t_ref <= spec.max_range)
    ray = scan.azimuth_index.astype(np.int64) * spec.n_beams + scan.ring
    assert np.array_equal(ray, np.flatnonzero(ok))
    agree = scan.instance == np.where(lab[ok] == 0, 3, -1)
    assert (~agree).sum() <= 2  # a ray exactly along an edge may go either way
    assert np.allclose(scan.range[agree], t_ref[ok][agree], atol=1e-4)


def test_kitti_like_hdl64e_returns_are_seeded_shadowed_and_quantised():
    spec = get_lidar_spec("hdl64e")
    scene = random_scene(2)
    sp = pose(0, 0, 1.73, 0)
    a = cast_scan(scene, spec, sp, rng=np.random.default_rng(7))
    b = cast_scan(scene, spec, sp, rng=np.random.default_rng(7))
    assert a.points.tobytes() == b.points.tobytes()  # same seed, same bytes
    shadow = spec.shadow_mask()
    ray = a.azimuth_index.astype(np.int64) * spec.n_beams + a.ring
    assert shadow.any() and not shadow[ray].any()  # the ego's body never returns
    exact = cast_scan(scene, spec.noiseless(), sp, rng=0)
    assert 0.5 < len(a) / len(exact) < 0.98  # fewer returns than hits
    q = a.points[:, 3] / 0.01
    assert np.allclose(q, np.round(q), atol=1e-3)  # KITTI's 0.01 intensity steps
    assert (a.points[:, 3] == 0).mean() > 0.15  # dark returns
