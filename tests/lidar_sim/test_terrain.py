"""lidar_sim.Terrain: sloped and rough ground met exactly, first hits, static flow."""

import numpy as np
import pytest

from lidar_sim import (
    Actor,
    LidarSimError,
    Scene,
    Terrain,
    cast_scan,
    cast_scan_rolling,
    get_lidar_spec,
    scene_flow,
    sensor_pose,
)

SPEC = get_lidar_spec("vlp16").noiseless()  # 28,800 rays: fast
X0, Y0 = 5012.3, -48.7  # far from the origin: sensor-centred casting


def _pose(terrain, x=X0, y=Y0, yaw=0.3):
    return sensor_pose(x, y, yaw, 1.73 + terrain.height(np.array([[x, y]]))[0])


def _world(scan, pose):
    return scan.xyz.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]


@pytest.mark.parametrize("terrain", [Terrain(0.02, -0.01), Terrain(0.01, 0.0, 0.04, 1.0, 5),
                                     Terrain(0.0, 0.0, 0.1, 0.5, 2),
                                     Terrain(0.0, 0.01, 0.02, 2.0, 4, undulation_sd=0.15),
                                     Terrain(camber=0.03, crown_y=Y0 + 1.3, camber_width=5.0),
                                     Terrain(0.0, 0.0, 0.02, 1.0, 6, undulation_sd=0.1,
                                             verge_sd=0.3, verge_from=1.0, verge_ramp=2.0,
                                             road=((X0 - 90, Y0 + 2, X0 + 90, Y0 + 2, 3.0),))])
def test_ground_points_lie_on_the_terrain(terrain):
    pose = _pose(terrain)
    scan = cast_scan(Scene([], 0.0, terrain=terrain), SPEC, pose, rng=0)
    assert len(scan) > 10_000 and scan.ground.all()
    w = _world(scan, pose)
    assert np.abs(w[:, 2] - terrain.height(w[:, :2])).max() < 1e-4


def test_first_hit_matches_brute_force_march():
    """Ranges of a rough-terrain scan against marching each ray in 2 mm steps."""
    terrain = Terrain(0.0, 0.0, 0.05, 1.0, 7)
    pose = _pose(terrain)
    scan = cast_scan(Scene([], 0.0, terrain=terrain), SPEC, pose, rng=0)
    dirs = SPEC.ray_directions()
    ray = scan.azimuth_index.astype(np.int64) * SPEC.n_beams + scan.ring
    pick = np.random.default_rng(0).choice(len(scan), 150, replace=False)
    ts = np.arange(0.5, SPEC.max_range + 0.01, 0.002)
    for k in pick:
        d = pose[:3, :3] @ dirs[ray[k]]
        p = pose[:3, 3] + ts[:, None] * d
        below = np.flatnonzero(p[:, 2] <= terrain.height(p[:, :2]))
        assert scan.range[k] == pytest.approx(ts[below[0]], abs=0.004)


def test_actors_occlude_the_terrain_and_keep_their_labels():
    terrain = Terrain(0.0, 0.0, 0.04, 1.0, 1)
    z = terrain.height(np.array([[X0 + 10, Y0]]))[0]
    car = Actor(3, "Car", [X0 + 10, Y0, z + 0.75, 4.0, 1.8, 1.5, 0.0], "car")
    pose = _pose(terrain, yaw=0.0)
    scan = cast_scan(Scene([car], 0.0, terrain=terrain), SPEC, pose, rng=0)
    on_car = scan.instance == 3
    assert on_car.sum() > 50
    assert not (scan.ground & on_car).any()
    assert (scan.ground == (scan.instance == -1)).all()


def test_ground_flow_is_static_and_lands_on_the_terrain():
    terrain = Terrain(0.01, 0.0, 0.04, 1.0, 9)
    scene = Scene([], 0.0, terrain=terrain)
    p0, p1 = _pose(terrain), _pose(terrain, X0 + 1.5, Y0 + 0.2, 0.35)
    scan = cast_scan(scene, SPEC, p0, rng=0)
    flow = scene_flow(scan, scene, scene, p0, p1)
    moved = (scan.xyz + flow).astype(np.float64) @ p1[:3, :3].T + p1[:3, 3]
    assert np.abs(moved - _world(scan, p0)).max() < 1e-4
    assert np.abs(moved[:, 2] - terrain.height(moved[:, :2])).max() < 1e-4


def test_same_seed_same_terrain_and_bad_values():
    a, b = Terrain(roughness_sd=0.03, seed=4), Terrain(roughness_sd=0.03, seed=4)
    xy = np.random.default_rng(1).uniform(-500, 500, (1000, 2))
    assert np.array_equal(a.roughness(xy), b.roughness(xy))
    assert 0.015 < a.roughness(xy).std() < 0.045
    assert not np.array_equal(a.roughness(xy), Terrain(roughness_sd=0.03, seed=5).roughness(xy))
    for kwargs in ({"slope_x": 0.5}, {"roughness_sd": -0.1}, {"roughness_sd": np.nan},
                   {"cell": 0.0}, {"camber": 0.2}, {"camber_width": -1.0}):
        with pytest.raises(LidarSimError):
            Terrain(**kwargs)
    with pytest.raises(LidarSimError, match="terrain"):
        scene = Scene([], 0.0, terrain=a)
        cast_scan_rolling(scene, scene, SPEC, np.eye(4), np.eye(4), rng=0)


def test_camber_falls_away_from_the_crown():
    """Heights (analytic: -camber * min(|y - crown|, width), at lattice vertices) and a
    scan's ground points on a cambered road."""
    terrain = Terrain(camber=0.02, crown_y=-2.0, camber_width=4.0)
    y = np.array([-2.0, -1.0, 0.0, 2.0, 5.0, -9.0, -2.0 + 256.0])
    h = terrain.height(np.column_stack([np.full(len(y), 4321.0), y]))
    np.testing.assert_allclose(h, [0.0, -0.02, -0.04, -0.08, -0.08, -0.08, 0.0], atol=1e-12)
    pose = sensor_pose(4321.4, -3.5, 0.1, 1.73 + terrain.height(np.array([[4321.4, -3.5]]))[0])
    scan = cast_scan(Scene([], 0.0, terrain=terrain), SPEC, pose, rng=0)
    w = _world(scan, pose)
    assert np.abs(w[:, 2] - terrain.height(w[:, :2])).max() < 1e-4
    far = np.abs(w[:, 1] + 2.0) > 4.5
    assert far.any() and np.allclose(w[far, 2], -0.08, atol=1e-4)


def test_verge_rises_beyond_the_road_only():
    """Road distances against shapely (an independent point-to-capsule distance), the road
    and its margin untouched, the verge's sd away from it, same seed same lattice."""
    import shapely

    from lidar_sim.terrain import TEXTURE, road_distance

    road = ((X0 - 60.0, Y0, X0 + 40.0, Y0 + 10.0, 3.5), (X0 + 40.0, Y0 + 10.0, X0 + 40.0,
                                                          Y0 + 90.0, 3.0))
    t = Terrain(verge_sd=0.2, verge_from=4.0, verge_ramp=2.0, road=road, seed=3)
    i = np.arange(TEXTURE, dtype=np.float64)
    cx, cy = X0 - 10.0, Y0 + 45.0  # the road's bounding-box centre: distances are taken there
    x, y = i + TEXTURE * np.round((cx - i) / TEXTURE), i + TEXTURE * np.round((cy - i) / TEXTURE)
    px, py = np.meshgrid(x, y, indexing="ij")
    pick = np.random.default_rng(0).choice(px.size, 2000, replace=False)
    pts = shapely.points(px.flat[pick], py.flat[pick])
    ref = np.min([np.maximum(shapely.distance(shapely.LineString([s[:2], s[2:4]]), pts) - s[4],
                             0.0) for s in road], axis=0)
    np.testing.assert_allclose(road_distance(t).flat[pick], ref, atol=1e-9)
    xy = np.column_stack([px.ravel(), py.ravel()])
    d = road_distance(t).ravel()
    h = t.height(xy)  # at the vertices: the lattice values themselves
    assert np.abs(h[d <= 4.0]).max() == 0.0  # the road and its sidewalks: no verge
    assert 0.12 < h[d >= 6.0].std() < 0.28
    again = Terrain(verge_sd=0.2, verge_from=4.0, verge_ramp=2.0, road=road, seed=3)
    assert np.array_equal(again.lattice(), t.lattice()) and t.rough and t.verge
    assert not Terrain(verge_sd=0.2).rough  # no road: nothing to measure from
    for kwargs in ({"verge_sd": 0.5}, {"verge_ramp": 0.0}, {"road": ((0, 0, 1, 1, 0.0),)},
                   {"road": ((0, 0, np.nan, 1, 2.0),)}):
        with pytest.raises(LidarSimError, match="terrain"):
            Terrain(**kwargs)
