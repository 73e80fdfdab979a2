"""The traffic's fast paths answer as highway-env does.

The road answers ``neighbour_vehicles`` from per-lane tables while the vehicles decide
(``envs.traffic.NeighbourTableRoad``) and our IDM vehicles reject far pairs before
highway-env's collision check (``TrafficIDMVehicle.handle_collisions``): each is checked
against highway-env's own method, on the scenarios' traffic and on pairs placed at the
rejection's threshold.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle

import envs  # noqa: F401
from envs.traffic import NeighbourTableRoad, TrafficIDMVehicle


@pytest.mark.parametrize("env_id, connected", [
    ("flowmot/HighwayDrive-v0", False), ("flowmot/HighwayDrive-v0", True),
    ("flowmot/MergeDrive-v0", False), ("flowmot/RoundaboutDrive-v0", True),
    ("flowmot/IntersectionDrive-v0", False), ("flowmot/CityDrive-v0", False),
])
def test_neighbour_tables_answer_as_highway_env(env_id, connected, monkeypatch):
    env = gym.make(env_id, config={"observation": "truth"})  # no scan is cast
    env.reset(seed=4)
    road = env.unwrapped.traffic.road
    assert isinstance(road, NeighbourTableRoad)
    road.neighbour_vehicles_connected_lanes = connected
    lanes = list(road.network.lanes_dict())
    tabled = NeighbourTableRoad.neighbour_vehicles
    checked = []

    def both(self, vehicle, lane_index=None):
        got = tabled(self, vehicle, lane_index)
        for index in (lane_index, *lanes[:: max(1, len(lanes) // 6)]):  # other lanes too
            want = Road.neighbour_vehicles(self, vehicle, index)
            again = tabled(self, vehicle, index)
            checked.append(again[0] is want[0] and again[1] is want[1])
        return got

    monkeypatch.setattr(NeighbourTableRoad, "neighbour_vehicles", both)
    for _ in range(12):
        env.step(1)
    assert len(checked) > 200 and all(checked)


def test_collision_rejection_matches_highway_env():
    env = gym.make("flowmot/HighwayDrive-v0", config={"observation": "truth"})
    env.reset(seed=1)
    road = env.unwrapped.traffic.road
    rng = np.random.default_rng(0)
    outcomes = []
    for _ in range(400):
        pair = []
        heading, speed = rng.uniform(-0.3, 0.3, 2), rng.uniform(0, 30, 2)
        lengths, widths = rng.uniform(3, 12, 2), rng.uniform(1.6, 2.6, 2)
        for cls in (TrafficIDMVehicle, IDMVehicle):
            a = cls(road, [0.0, 0.0], heading[0], speed[0])
            b = cls(road, [0.0, 0.0], heading[1], speed[1])
            for v, k in ((a, 0), (b, 1)):
                v.LENGTH, v.WIDTH = lengths[k], widths[k]
                v.diagonal = float(np.hypot(lengths[k], widths[k]))
            pair.append((a, b))
        reach = (pair[0][0].diagonal + pair[0][1].diagonal) / 2 + speed[0] * 0.1
        gap = reach * rng.choice([0.3, 0.9, 1.0, 1.0 + 1e-12, 1.1, 3.0])
        angle = rng.uniform(-np.pi, np.pi)
        for a, b in pair:
            b.position = np.array([gap * np.cos(angle), gap * np.sin(angle)])
            a.handle_collisions(b, 0.1)
        (fa, fb), (ha, hb) = pair
        outcomes.append((fa.crashed, fb.crashed, tuple(np.atleast_1d(fa.impact)),
                         tuple(np.atleast_1d(fb.impact)))
                        == (ha.crashed, hb.crashed, tuple(np.atleast_1d(ha.impact)),
                            tuple(np.atleast_1d(hb.impact))))
        outcomes[-1] = (outcomes[-1], ha.crashed or ha.impact is not None)
    assert all(same for same, _ in outcomes)
    assert sum(hit for _, hit in outcomes) > 50  # the near pairs do collide or touch
