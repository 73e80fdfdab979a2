"""Episodes: reproducibility, stable ids, roadside content, rendering."""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np
import pytest
import shapely

import envs  # noqa: F401
from envs import roadside


def _digest(env_id: str, seed: int, steps: int = 4, config: dict | None = None) -> str:
    env = gym.make(env_id, config={"lidar": "vlp16", **(config or {})})
    env.reset(seed=seed)
    info = env.unwrapped.labels()
    h = hashlib.sha256()
    for i in range(steps + 1):
        if i:
            env.step(1)
            info = env.unwrapped.labels()
            h.update(info["flow"].tobytes())
        for key in ("points", "instance", "ground"):
            h.update(np.ascontiguousarray(info["lidar"][key]).tobytes())
        h.update(info["boxes"].tobytes())
        h.update(info["track_ids"].tobytes())
        h.update(",".join(info["categories"]).encode())
    return h.hexdigest()


@pytest.mark.parametrize("env_id", ["flowmot/HighwayLidar-v0", "flowmot/IntersectionLidar-v0"])
def test_reset_seed_is_bit_for_bit_reproducible(env_id):
    assert _digest(env_id, 7) == _digest(env_id, 7)
    assert _digest(env_id, 7) != _digest(env_id, 8)


def test_reset_seed_reproducible_within_one_env():
    env = gym.make("flowmot/TwoWayLidar-v0", config={"lidar": "vlp16"})
    env.reset(seed=3)
    a = env.unwrapped.labels()
    env.step(1)
    env.reset(seed=3)
    b = env.unwrapped.labels()
    np.testing.assert_array_equal(a["lidar"]["points"], b["lidar"]["points"])
    np.testing.assert_array_equal(a["boxes"], b["boxes"])


def test_track_ids_are_stable_and_parked_cars_static():
    env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16", "parked_density": 0.6})
    env.reset(seed=1)
    u = env.unwrapped
    vehicles = {u.world.track_id(v): v for v in u.traffic.road.vehicles}
    parked = {p.track_id: p.box_world.copy() for p in u.world.parked}
    assert len(parked) > 10
    for _ in range(5):
        env.step(1)
        info = env.unwrapped.labels()
    for v in u.traffic.road.vehicles:
        assert vehicles[u.world.track_id(v)] is v  # same object, same id
    for p in u.world.parked:
        np.testing.assert_array_equal(p.box_world, parked[p.track_id])
    ids = info["track_ids"]
    assert len(set(ids.tolist())) == len(ids)
    assert 0 not in ids  # the ego is never labelled
    static = np.isin(ids, list(parked))
    assert static.any() and np.allclose(info["velocities"][static], 0)


@pytest.mark.parametrize("env_id", ["flowmot/HighwayLidar-v0", "flowmot/MergeLidar-v0",
                                    "flowmot/RoundaboutLidar-v0"])
def test_roadside_objects_stay_off_the_road(env_id):
    env = gym.make(env_id, config={"lidar": "vlp16"})
    env.reset(seed=5)
    u = env.unwrapped
    road = u.traffic.road
    lanes = road.network.lanes_list()
    surface = roadside.road_polygon(lanes, np.asarray(u.traffic.vehicle.position), 2000.0)
    boxes = np.array([p.box_world for p in u.world.parked])
    assert len(boxes) > 5
    # back to highway-env's plane (y flips) to compare with its lanes
    polys = roadside.footprints(boxes[:, :2] * [1, -1], -boxes[:, 6], boxes[:, 3], boxes[:, 4])
    assert not shapely.intersects(surface, polys).any()
    buildings = np.array(u.world.buildings_world)
    assert len(buildings) > 5
    houses = roadside.footprints(buildings[:, :2] * [1, -1], -buildings[:, 6], buildings[:, 3],
                                 buildings[:, 4])
    assert not shapely.intersects(shapely.buffer(surface, 1.9), houses).any()
    assert not shapely.intersects(shapely.union_all(polys), houses).any()
    assert len(u._structures) > len(buildings)  # guard rails too
    categories = {a.category for a in u.world.agents}
    assert categories == {"Pedestrian", "Cyclist"}


def test_guard_rails_are_unlabelled_non_ground_points():
    env = gym.make("flowmot/HighwayLidar-v0",
                   config={"lidar": "vlp16", "parked_vehicles": False, "lidar_noise": False,
                           "buildings": False, "terrain_roughness": 0.0,
                           "terrain_undulation": 0.0, "terrain_verge": 0.0})  # flat
    env.reset(seed=0)
    info = env.unwrapped.labels()
    scan = info["lidar"]
    rail = (scan["instance"] == -1) & ~scan["ground"]
    assert rail.sum() > 50
    assert np.abs(scan["points"][rail, 2] + 1.73).max() <= 0.8 + 1e-3  # rails are 0.8 m high


def test_speed_scale_and_ego_speed():
    slow = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16", "speed_scale": 0.5})
    slow.reset(seed=0)
    fast = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16", "speed_scale": 2.0,
                                                       "ego_speed": 50.0})
    fast.reset(seed=0)
    lanes_slow = slow.unwrapped.traffic.road.network.lanes_list()
    lanes_fast = fast.unwrapped.traffic.road.network.lanes_list()
    assert lanes_slow[0].speed_limit == pytest.approx(15.0)
    assert lanes_fast[0].speed_limit == pytest.approx(60.0)
    npc_slow = [v.target_speed for v in slow.unwrapped.traffic.road.vehicles[1:]]
    npc_fast = [v.target_speed for v in fast.unwrapped.traffic.road.vehicles[1:]]
    assert np.mean(npc_fast) == pytest.approx(4 * np.mean(npc_slow), rel=0.2)
    for _ in range(10):
        fast.step(1)
        info = fast.unwrapped.labels()
    assert info["speed"] > 45.0  # above highway-env's own 40 m/s cap


def test_render_rgb_array_draws_the_scene():
    env = gym.make("flowmot/RoundaboutLidar-v0", config={"lidar": "vlp16"},
                   render_mode="rgb_array")
    env.reset(seed=0)
    env.step(1)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    coloured = (image.max(axis=2) - image.min(axis=2)) > 60
    assert coloured.mean() > 0.001  # instance colours and boxes, not a blank frame


def test_buildings_return_tall_unlabelled_points():
    env = gym.make("flowmot/TwoWayLidar-v0", config={"lidar": "vlp16", "guard_rails": False})
    env.reset(seed=0)
    info = env.unwrapped.labels()
    scan = info["lidar"]
    walls = (scan["instance"] == -1) & ~scan["ground"]
    assert (scan["points"][walls, 2] + 1.73 > 2.0).sum() > 100  # above any rail or car roof
    off = gym.make("flowmot/TwoWayLidar-v0",
                   config={"lidar": "vlp16", "guard_rails": False, "buildings": False,
                           "roadside_clutter": False})
    off.reset(seed=0)
    info = off.unwrapped.labels()
    scan = info["lidar"]
    assert not ((scan["instance"] == -1) & ~scan["ground"]).any()
