"""Urban roadside clutter (envs.roadside.place_clutter): placed off the road, seeded, static
background; raised sidewalks are ground."""

import numpy as np
import shapely

from envs import roadside
from envs.lidar_env import LidarTrafficEnv
from envs.traffic import hw_to_world_xy


def _env(name, **config):
    env = LidarTrafficEnv(name, {"duration": 1.0, "pedestrians": 0, "cyclists": 0, **config})
    _, info = env.reset(seed=3)
    return env, info


def test_clutter_off_the_road_seeded_and_background():
    env, info = _env("two-way")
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
    again, _ = _env("two-way")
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
