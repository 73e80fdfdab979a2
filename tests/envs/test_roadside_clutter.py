"""Urban roadside clutter (envs.roadside.place_clutter): placed off the road, seeded, static
background; raised sidewalks are ground."""

import numpy as np
import pytest
import shapely

from envs import make_lidar_env, roadside
from envs.traffic import hw_to_world_xy
from flowmot.errors import InputError


def _env(name, **config):
    env = make_lidar_env(name, {"duration": 1.0, "pedestrians": 0, "cyclists": 0, **config})
    env.reset(seed=3)
    return env, env.labels()


def test_clutter_off_the_road_seeded_and_background():
    env, info = _env("two-way", terrain_roughness=0.0, terrain_undulation=0.0)
    clutter = env.world.clutter
    cats = {item.category for item in clutter.items}
    assert {"Pole", "Sign", "Trunk", "Vegetation"} <= cats
    assert clutter.sidewalk_polylines_world
    lanes = list(env.traffic.road.network.lanes_dict().values())
    ego_hw = np.asarray(env.traffic.vehicle.position)
    road = roadside.road_polygon(lanes, ego_hw, 400.0)
    road_world = shapely.transform(road, hw_to_world_xy)
    kept = [i for i in clutter.items if i.category != "Vegetation"]  # crowns may overhang
    centres = shapely.points(np.array([i.box_world[:2] for i in kept]))
    assert len(kept) > 10 and not shapely.intersects(road_world, centres).any()
    # clutter is static background: no instance ids beyond the labelled actors
    lidar = info["lidar"]
    labelled = set(np.unique(lidar["instance"])) - {-1}
    assert labelled <= set(info["track_ids"].tolist()) | {a.actor_id for a in env._static_actors}
    # some sidewalk returns, labelled ground, lie ~0.15 m above the road
    z_world = lidar["points"][:, 2] + 1.73
    raised = lidar["ground"] & (np.abs(z_world - roadside.CURB_HEIGHT) < 0.05)
    assert raised.sum() > 100
    again, _ = _env("two-way", terrain_roughness=0.0, terrain_undulation=0.0)
    boxes = np.array([i.box_world for i in clutter.items])
    assert np.array_equal(boxes, np.array([i.box_world for i in again.world.clutter.items]))
    env.close()
    again.close()


def test_no_clutter_on_highways_or_when_off():
    env, _ = _env("highway")
    assert env.world.clutter is None
    env.close()
    env, _ = _env("two-way", roadside_clutter=False)
    assert env.world.clutter is None
    env.close()


def test_actors_and_labels_stand_on_the_terrain():
    """With the default swell (sd 12 cm), every labelled actor's points stay within its
    label box in height: actors, labels and sensor are all lifted onto the terrain."""
    env, info = _env("two-way")
    assert env._terrain is not None and env._terrain.undulation_sd > 0
    lidar = info["lidar"]
    checked = 0
    for tid, box in zip(info["track_ids"], info["boxes"], strict=True):
        z = lidar["points"][lidar["instance"] == tid, 2]
        if len(z) < 20:
            continue
        bottom, top = box[2] - box[5] / 2, box[2] + box[5] / 2
        assert z.min() > bottom - 0.1 and z.max() < top + 0.1  # tilt 0.9 deg: a few cm
        checked += 1
    assert checked >= 3
    ground_z = lidar["points"][lidar["ground"], 2]
    near = np.hypot(*lidar["points"][lidar["ground"], :2].T) < 6
    assert abs(np.median(ground_z[near]) + 1.73) < 0.1  # the sensor rides 1.73 m up
    env.close()


def test_camber_follows_the_two_way_road_only():
    env, info = _env("two-way", terrain_camber=0.02)
    t = env._terrain
    lanes = env.traffic.road.network.lanes_list()
    edges = [float(lane.start[1]) + sign * lane.width / 2 for lane in lanes for sign in (-1, 1)]
    assert t.camber == 0.02 and t.crown_y == -(min(edges) + max(edges)) / 2  # world y flips
    assert t.camber_width == (max(edges) - min(edges)) / 2
    lidar = info["lidar"]
    assert lidar["ground"].sum() > 1000
    env.close()
    env, _ = _env("highway", terrain_camber=0.02)  # one-way: no crown
    assert env._terrain.camber == 0.0
    env.close()
    with pytest.raises(InputError, match="terrain_camber"):
        make_lidar_env("two-way", {"terrain_camber": 0.5})


def test_verge_begins_behind_the_sidewalk():
    """The default terrain of an urban street carries a verge measured from its lanes,
    beginning at the sidewalk's back edge; the road's own ground stays as flat as without
    it; no verge where there are no sidewalks (highway) or when it is 0."""
    env, info = _env("two-way")
    t = env._terrain
    assert t.verge and t.verge_sd == 0.2
    assert t.verge_from == roadside.kerb_offset(0.6) + roadside.SIDEWALK_WIDTH
    flat, flat_info = _env("two-way", terrain_verge=0.0)
    assert not flat._terrain.verge
    lanes = list(env.traffic.road.network.lanes_dict().values())
    road_world = shapely.transform(
        roadside.road_polygon(lanes, np.asarray(env.traffic.vehicle.position), 200.0),
        hw_to_world_xy)
    xy = np.random.default_rng(2).uniform(-100, 100, (4000, 2)) + env.sensor_pose()[:2, 3]
    d = shapely.distance(road_world, shapely.points(xy))
    # heights interpolate the 1 m lattice's vertices: keep a cell's diagonal from the edges
    near, far = d < t.verge_from - 1.5, d > t.verge_from + roadside.VERGE_RAMP + 1.5
    np.testing.assert_array_equal(t.height(xy[near]), flat._terrain.height(xy[near]))
    assert np.std(t.height(xy[far]) - flat._terrain.height(xy[far])) > 0.1
    env.close()
    flat.close()
    env, _ = _env("highway")
    assert not env._terrain.verge
    env.close()
    with pytest.raises(InputError, match="terrain_verge"):
        make_lidar_env("two-way", {"terrain_verge": 0.5})


def _footprint(box):
    """World footprint of a box ``[x, y, z, l, w, h, yaw]`` (shapely, independent of
    roadside.footprints)."""
    rect = shapely.box(-box[3] / 2, -box[4] / 2, box[3] / 2, box[4] / 2)
    rect = shapely.affinity.rotate(rect, float(box[6]), origin=(0, 0), use_radians=True)
    return shapely.affinity.translate(rect, float(box[0]), float(box[1]))


def test_garden_walls_stand_behind_the_sidewalk():
    """Walls lie just behind the sidewalk's back edge (kerb + 3 m from the lanes), within
    their height range, off every other item; the parked cars and the street furniture and
    trees placed before them are the same as without walls (hedges fill the slots left)."""
    flat = {"terrain_roughness": 0.0, "terrain_undulation": 0.0, "terrain_verge": 0.0}
    env, info = _env("two-way", garden_walls=1.0, **flat)
    bare, _ = _env("two-way", **flat)
    items = env.world.clutter.items
    walls = [i.box_world for i in items if i.category == "Wall"]
    others = [i.box_world for i in items if i.category != "Wall"]
    assert len(walls) > 40
    def before(clutter):  # poles, signs, trunks and their crowns: drawn before the walls
        return [i.box_world for i in clutter.items if i.category != "Wall"
                and not (i.shape == "foliage" and i.box_world[2] - i.box_world[5] / 2 < 1.0)]
    np.testing.assert_array_equal(before(env.world.clutter), before(bare.world.clutter))
    assert [p.box_world.tolist() for p in env.world.parked] == \
        [p.box_world.tolist() for p in bare.world.parked]
    lanes = list(env.traffic.road.network.lanes_dict().values())
    road = shapely.transform(
        roadside.road_polygon(lanes, np.asarray(env.traffic.vehicle.position), 400.0),
        hw_to_world_xy)
    back = roadside.kerb_offset(0.6) + roadside.SIDEWALK_WIDTH
    centre_d = shapely.distance(road, shapely.points(np.array(walls)[:, :2]))
    np.testing.assert_allclose(centre_d, back + 0.25, atol=1e-6)  # a straight road
    heights = np.array(walls)[:, 5]
    assert heights.min() >= roadside.WALL_HEIGHT[0] and heights.max() <= roadside.WALL_HEIGHT[1]
    standing = [b for b in others if b[2] - b[5] / 2 < 1.0]  # crowns overhang: left out
    others_union = shapely.union_all([_footprint(b) for b in standing])
    assert not any(shapely.intersects(_footprint(w), others_union) for w in walls)
    # the walls return points, labelled background
    lidar = info["lidar"]
    assert (lidar["instance"] == -1).sum() > (~lidar["ground"]).sum() * 0.2
    env.close()
    bare.close()


def test_building_frontage_and_walls_are_checked():
    env, _ = _env("two-way", building_frontage_min=15.0, building_frontage_max=17.5)
    frontage = np.array([b[3] for b in env.world.buildings_world])
    assert len(frontage) > 5 and frontage.min() >= 15.0 and frontage.max() <= 17.5
    env.close()
    with pytest.raises(InputError, match="building_frontage_min.*at most"):
        make_lidar_env("two-way", {"building_frontage_min": 12.0, "building_frontage_max": 9.0})
    with pytest.raises(InputError, match="building_frontage_max"):
        make_lidar_env("two-way", {"building_frontage_max": 20.0})
    with pytest.raises(InputError, match="garden_walls"):
        make_lidar_env("two-way", {"garden_walls": 1.5})


def test_city_static_world_keys_are_config_keys():
    from envs.config import CONFIG_KEYS, check_value
    from envs.world import STATIC_WORLD
    for name, value in STATIC_WORLD["city"].items():
        check_value(name, CONFIG_KEYS[name], value)
    env = make_lidar_env("city", {"duration": 1.0, **STATIC_WORLD["city"]})
    env.reset(seed=2)
    cats = [i.category for i in env.world.clutter.items]
    assert cats.count("Wall") > 10
    env.close()


@pytest.mark.parametrize("seed", [0, 1])
def test_facades_and_walls_keep_their_setback_on_both_sides_of_a_two_way_street(seed):
    """On the city's main street (one lane each way) every facade stands the setback from
    the road and every garden wall just behind the sidewalk, on the north side as on the
    south: a border of a lane that lies on the centre line has no slots (measured from it,
    the north houses stood a lane width closer, on the sidewalk)."""
    import gymnasium as gym

    env = gym.make("flowmot/CityLidar-v0", config={"cast_scan": False, "observation": "truth"})
    env.reset(seed=seed)
    u = env.unwrapped
    lanes = [u.traffic.road.network.get_lane(i) for i in (("w", "e", 0), ("E", "W", 0))]
    main_road = shapely.transform(
        roadside.road_polygon(lanes, np.asarray(u.traffic.vehicle.position), 1000.0),
        hw_to_world_xy)
    setback = float(u.config["building_setback"])
    facades = {"north": [], "south": []}
    for b in u.world.buildings_world:
        if abs(np.cos(b[6])) > 0.9:  # facing the main street
            facades["north" if b[1] > 0 else "south"].append(
                shapely.distance(main_road, _footprint(b)))
    assert len(facades["north"]) > 3 and len(facades["south"]) > 3
    for side, d in facades.items():
        np.testing.assert_allclose(d, setback, atol=0.05, err_msg=side)
    back = roadside.kerb_offset(float(u.config["parked_gap"])) + roadside.SIDEWALK_WIDTH
    walls = [i.box_world for i in u.world.clutter.items if i.category == "Wall"
             and abs(np.cos(i.box_world[6])) > 0.9 and abs(i.box_world[1]) < 20]
    assert {w[1] > 0 for w in walls} == {True, False}
    wall_d = shapely.distance(main_road, shapely.points(np.array(walls)[:, :2]))
    np.testing.assert_allclose(wall_d, back + 0.25, atol=1e-6)
    env.close()
