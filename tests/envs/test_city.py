"""The city scene: signal plans and the stop-line controller against hand-worked cases,
and the invariants of its episodes (no overlaps, parked cars static, red lines held,
crossers on green only, flow exact on its actors), the same checks as the other scenes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import shapely
from highway_env.road.lane import StraightLane
from highway_env.road.road import RoadNetwork

import envs  # noqa: F401
from envs import roadside
from envs.city import CityCyclist, CityIDMVehicle, validate_city
from envs.city_people import CityWalker
from envs.signals import AMBER, CROSS, GREEN, MAIN, RED, SignalPlan, SignalRoad, StopLine
from flowmot.errors import InputError
from tests.envs.test_flow import actor_surface_hits

FAST = {"cast_scan": False, "observation": "truth"}


def test_signal_plan_states_by_hand():
    plan = SignalPlan(main_green=20, cross_green=10, amber=3, all_red=2)
    assert plan.cycle == 40
    # main: green 0-20, amber 20-23, red 23-40; cross: green 25-35, amber 35-38, red else
    expected = {0: (GREEN, RED), 19.9: (GREEN, RED), 21: (AMBER, RED), 24: (RED, RED),
                26: (RED, GREEN), 36: (RED, AMBER), 39: (RED, RED), 41: (GREEN, RED)}
    for t, (main, cross) in expected.items():
        assert (plan.state(MAIN, t), plan.state(CROSS, t)) == (main, cross), t
    assert plan.wait_for_green(CROSS, 0.0) == 25.0
    shifted = SignalPlan(20, 10, 3, 2, offset=5.0)
    assert shifted.state(CROSS, 20.0) == GREEN and shifted.wait_for_green(MAIN, 0.0) == 35.0
    with pytest.raises(InputError, match="main_green"):
        SignalPlan(0, 10, 3, 2)


def _one_lane_road(red_for: float, speed: float = 12.0, start: float = 20.0):
    """One straight lane, a stop line at 100 m, red for ``red_for`` seconds, an IDM car."""
    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [400, 0], speed_limit=14.0))
    plan = SignalPlan(main_green=30.0, cross_green=red_for, amber=0.0, all_red=0.0,
                      offset=30.0)  # the main group starts red for red_for seconds
    road = SignalRoad(network=net, np_random=np.random.default_rng(0),
                      stop_lines=(StopLine(("a", "b", 0), 100.0, plan, MAIN),))
    lane = net.get_lane(("a", "b", 0))
    car = CityIDMVehicle(road, lane.position(start, 0), heading=0.0, speed=speed,
                         target_lane_index=("a", "b", 0), target_speed=14.0)
    car.enable_lane_change = False
    road.vehicles.append(car)
    return road, car


def _run(road, seconds, hz=10):
    fronts = []
    for _ in range(int(seconds * hz)):
        road.act()
        road.step(1 / hz)
        car = road.vehicles[0]
        fronts.append(car.position[0] + car.LENGTH / 2)
    return np.array(fronts)


def test_a_car_stops_before_a_red_line_and_goes_on_green():
    road, car = _one_lane_road(red_for=20.0)
    fronts = _run(road, 19.0)
    assert fronts.max() <= 100.0  # never over the line while red
    assert 100.0 - fronts[-1] < 2.5 and car.speed < 0.05  # waits just before it
    fronts = _run(road, 10.0)  # green from t = 20 s
    assert fronts[-1] > 110.0


def test_a_queue_forms_behind_the_first_car():
    road, first = _one_lane_road(red_for=30.0)
    lane = road.network.get_lane(("a", "b", 0))
    second = CityIDMVehicle(road, lane.position(5.0, 0), heading=0.0, speed=12.0,
                            target_lane_index=("a", "b", 0), target_speed=14.0)
    road.vehicles.append(second)
    _run(road, 25.0)
    assert first.speed < 0.05 and second.speed < 0.05
    gap = first.position[0] - second.position[0] - (first.LENGTH + second.LENGTH) / 2
    assert 0.5 < gap < 8.0  # IDM's jam distance behind the first, not at the line


def test_amber_drive_through_when_too_close_to_stop():
    """12 m/s, 8 m from the line when amber begins: v^2 / 2b = 14.4 m > 8 m, so it goes."""
    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [400, 0], speed_limit=14.0))
    plan = SignalPlan(main_green=1.0, cross_green=20.0, amber=3.0, all_red=1.0, offset=1.0)
    road = SignalRoad(network=net, np_random=np.random.default_rng(0),
                      stop_lines=(StopLine(("a", "b", 0), 100.0, plan, MAIN),))
    lane = net.get_lane(("a", "b", 0))
    car = CityIDMVehicle(road, lane.position(100.0 - 8.0 - 2.5, 0), heading=0.0, speed=12.0,
                         target_lane_index=("a", "b", 0), target_speed=14.0)
    road.vehicles.append(car)
    assert road.state(road.stop_lines[0]) == AMBER
    assert _run(road, 3.0)[-1] > 120.0


@pytest.mark.parametrize("city, key", [
    ({"walkers_per_100m": -1.0}, "walkers_per_100m must be in [0, 20]"),
    ({"signal_cycle": 0}, "signal_cycle must be in [10, 240]"),
    ({"walkers_per_100m": 20.0, "standers_per_100m": 20.0, "groups_per_100m": 10.0},
     "more pedestrians than the pavement holds"),
    ({"block_length_min": 200.0, "block_length_max": 100.0}, "block_length_min"),
    ({"signal_cycle": 12.0, "signal_amber": 5.0}, "leaves no green"),
    ({"pedestrians": 3}, "unknown city key 'pedestrians'"),
    # the episode kinds' keys
    ({"ego_red_share": 1.0, "ego_red_left_max": 100.0, "ego_red_left_min": 1.0},
     "ego_red_left_max .* exceeds the main street's red"),
    ({"ego_red_share": 0.0, "ego_green_left_max": 100.0}, "ego_green_left_max .* exceeds"),
    ({"ego_red_left_min": 20.0, "ego_red_left_max": 10.0}, "ego_red_left_min"),
    ({"green_pedestrian_scale": 1.5}, "green_pedestrian_scale must be in [0, 1]"),
])
def test_bad_city_keys_are_one_line_errors(city, key):
    with pytest.raises(InputError, match=key.replace("[", r"\[").replace("]", r"\]")) as err:
        env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": city}})
        env.reset(seed=0)
    assert "\n" not in str(err.value)


def test_defaults_are_valid_and_documented():
    from envs.city import CITY_DEFAULTS

    assert validate_city({}) == {k: v[0] for k, v in CITY_DEFAULTS.items()}
    assert all(v[1] <= v[0] <= v[2] and v[3].startswith("[") for v in CITY_DEFAULTS.values())


def _footprints(boxes_world):
    b = np.asarray(boxes_world).reshape(-1, 7)
    shrink = 0.05  # touching within rounding is not an overlap
    return roadside.footprints(b[:, :2], b[:, 6], b[:, 3] - shrink, b[:, 4] - shrink)


BUSY = {"walkers_per_100m": 3.0, "standers_per_100m": 1.0, "groups_per_100m": 0.5,
        "crossers_per_junction": 4.0, "cyclists_per_km": 6.0,
        "green_pedestrian_scale": 1.0}  # more of everything to collide


def _episode(seed, steps=80, city=None):
    env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": city or {}}})
    env.reset(seed=seed)
    u = env.unwrapped
    road = u.traffic.road
    record = {"overlaps": [], "red_crossings": [], "parked": [], "crashed": False,
              "ego_waited": False}
    parked = {p.track_id: p.box_world.copy() for p in u.world.parked}
    before = {}
    for step in range(steps + 1):
        if step:
            env.step(1)
        objects = u.world.objects(road.vehicles, u.traffic.vehicle)
        boxes = np.vstack([objects.boxes_world, u.world.ego_box_world(u.traffic.vehicle)])
        polys = _footprints(boxes)
        tree = shapely.STRtree(polys)
        pairs = tree.query(polys, predicate="intersects")
        record["overlaps"] += [(step, int(a), int(b)) for a, b in pairs.T if a < b]
        for tid, box in zip(objects.track_ids, objects.boxes_world, strict=True):
            if int(tid) in parked and not np.array_equal(box, parked[int(tid)]):
                record["parked"].append((step, int(tid)))
        now = {}
        for v in road.vehicles:
            line, gap = road.next_line(v)
            now[id(v)] = (line, road.state(line) if line else None)
            old = before.get(id(v))
            if old and old[0] is not None and old[0] is not line and old[1] == RED \
                    and now[id(v)][0] is not old[0]:
                record["red_crossings"].append((step, type(v).__name__))
            if v is u.traffic.vehicle and line is not None and road.state(line) == RED \
                    and v.speed < 0.1:
                record["ego_waited"] = True
        before = now
        record["crashed"] |= any(v.crashed for v in road.vehicles)
    return env, record


@pytest.mark.parametrize("seed", [0, 3])
def test_city_episode_invariants(seed):
    env, record = _episode(seed, city=BUSY)
    assert record["overlaps"] == []
    assert record["parked"] == []
    assert record["red_crossings"] == []
    assert not record["crashed"]
    u = env.unwrapped
    assert len(u.world.parked) > 20
    counts = {c: u.world.objects(u.traffic.road.vehicles, u.traffic.vehicle).categories.count(c)
              for c in ("Car", "Pedestrian")}
    assert counts["Car"] > 20 and counts["Pedestrian"] >= 5


def test_the_ego_queues_at_red_in_some_episodes():
    waited = [_episode(seed, steps=100)[1]["ego_waited"] for seed in range(4)]
    assert any(waited) and not all(waited)


def test_crossers_walk_only_while_the_traffic_they_cross_is_red():
    env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": {
        "crossers_per_junction": 8.0}}})
    checked = 0
    for seed in range(4):
        env.reset(seed=seed)
        road = env.unwrapped.traffic.road
        for agent in env.unwrapped.world.agents:
            if not (isinstance(agent, CityWalker) and agent.across):
                continue
            along_main = abs(agent.lane.direction[0]) > 0.5
            x = agent.lane.position(agent.s0, 0.0)[0] if along_main else agent.lane.start[0]
            junction = min(road.junctions, key=lambda j: abs(j.x - x))
            group = CROSS if along_main else MAIN  # the green of the traffic not crossed
            for t in np.arange(0.0, 120.0, 0.1):  # the schedule beyond the episode too
                walked = agent.speed * (t - agent.wait)
                if 0.0 < walked < agent.distance:  # off the kerb
                    assert junction.plan.state(group, t) == GREEN, (seed, t, agent.track_id)
                    checked += 1
    assert checked > 20


def test_cyclists_are_labelled_and_ride_in_the_lane():
    env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": {
        "cyclists_per_km": 30.0}}})
    env.reset(seed=1)
    u = env.unwrapped
    cyclists = [v for v in u.traffic.road.vehicles if isinstance(v, CityCyclist)]
    assert cyclists
    objects = u.world.objects(u.traffic.road.vehicles, u.traffic.vehicle)
    ids = {u.world.track_id(v) for v in cyclists}
    for tid, cat, box in zip(objects.track_ids, objects.categories, objects.boxes_world,
                             strict=True):
        if int(tid) in ids:
            assert cat == "Cyclist" and box[3] < 2.2 and box[4] < 0.9
    for _ in range(10):
        env.step(1)
    assert max(v.speed for v in cyclists) <= 6.0 + 1e-6  # their own target speeds


def test_city_reset_is_reproducible():
    def digest(seed):
        env = gym.make("flowmot/CityLidar-v0", config=FAST)
        env.reset(seed=seed)
        for _ in range(3):
            env.step(1)
        u = env.unwrapped
        o = u.world.objects(u.traffic.road.vehicles, u.traffic.vehicle)
        return o.boxes_world.round(9).tobytes() + o.track_ids.tobytes()

    assert digest(5) == digest(5)
    assert digest(5) != digest(6)


def test_flow_is_exact_on_city_actors():
    """p + flow lands on the same actor surface one scan later, pedestrians and cyclists
    included (brute-force point-to-triangle distance)."""
    env = gym.make("flowmot/CityLidar-v0", config={
        "lidar": "vlp16", "lidar_noise": False, "frame_rate": 5.0,
        "traffic": {"city": {"cyclist_ahead_share": 1.0, "crossers_per_junction": 6.0}}})
    env.reset(seed=4)
    u = env.unwrapped
    env.step(1)
    prev_scan = u._frame.scan
    env.step(1)
    info = u.labels()
    hits = actor_surface_hits(prev_scan, info["flow"], u._frame.scene, info["ego_pose"])
    checked = sum(n for _, n, _, _ in hits)
    close = sum(c for _, _, c, _ in hits)
    kinds = {category for category, _, _, _ in hits}
    assert checked > 200 and close / checked >= 0.99
    assert {"Car", "Cyclist"} <= kinds


def test_parking_runs_keep_the_renewal_share_of_each_kerb():
    """An alternating renewal process of exponential runs (mean 30 m) and breaks (20 m)
    covers 30 / (30 + 20) = 0.6 of a long kerb, in about 1500 / 50 runs."""
    from types import SimpleNamespace

    from envs.city import _ParkingRuns

    runs = _ParkingRuns(np.random.default_rng(0), 30.0, 20.0)
    road = SimpleNamespace(junctions=())
    xs = np.arange(-500.0, 1000.0, 0.5)
    for y_world in (-5.2, 5.2):  # both kerbs of the main street, drawn independently
        kept = np.array([runs.parks(np.array([x, y_world, 0.8, 4.2, 1.8, 1.6, 0.0]), road)
                         for x in xs])
        assert abs(kept.mean() - 0.6) < 0.1
        assert 15 < np.count_nonzero(np.diff(kept.astype(int)) == 1) < 50
    assert len(runs.kerbs) == 2
    every = _ParkingRuns(np.random.default_rng(0), 1000.0, 1.0)  # the no-break limit
    assert np.mean([every.parks(np.array([x, 5.2, 0.8, 4.2, 1.8, 1.6, 0.0]), road)
                    for x in xs]) > 0.99


def _first_change(road, line, state, dt=0.05):
    """Seconds from 0 until the line's light leaves ``state``, found by scanning the
    plan's state function (independent of the offset arithmetic that set it)."""
    t = 0.0
    while line.plan.state(line.group, t) == state:
        t += dt
    return t


@pytest.mark.parametrize("kind", ["red", "green"])
def test_the_ego_light_starts_red_or_green_for_the_drawn_time(kind):
    city = {"ego_red_share": 1.0 if kind == "red" else 0.0,
            "ego_red_left_min": 6.0, "ego_red_left_max": 9.0,
            "ego_green_left_min": 12.0, "ego_green_left_max": 15.0}
    env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": city}})
    lefts = []
    for seed in range(6):
        env.reset(seed=seed)
        road, ego = env.unwrapped.traffic.road, env.unwrapped.traffic.vehicle
        line, gap = road.next_line(ego)
        assert road.state(line) == (RED if kind == "red" else GREEN) and gap > 0
        assert road.ego_red is (kind == "red")
        lefts.append(_first_change(road, line, RED if kind == "red" else GREEN))
    low, high = (6.0, 9.0) if kind == "red" else (12.0, 15.0)
    assert all(low - 0.06 <= t <= high + 0.06 for t in lefts), lefts
    assert max(lefts) - min(lefts) > 0.5  # drawn, not fixed


def test_crossers_come_in_the_integer_part_or_one_more():
    """crossers_per_junction 2.5 at a red: 2 or 3 crossers, never a Poisson 0 or 5; none
    where the ego's light is green and green_pedestrian_scale is 0."""
    def crossers(city, seed):
        env = gym.make("flowmot/CityLidar-v0", config={**FAST, "traffic": {"city": {
            "crossers_per_junction": 2.5, **city}}})
        env.reset(seed=seed)
        return sum(isinstance(a, CityWalker) and a.across for a in env.unwrapped.world.agents)

    red = [crossers({"ego_red_share": 1.0}, seed) for seed in range(8)]
    assert set(red) <= {2, 3} and 2 in red and 3 in red
    green = {"ego_red_share": 0.0, "green_pedestrian_scale": 0.0}
    assert [crossers(green, seed) for seed in range(3)] == [0, 0, 0]
