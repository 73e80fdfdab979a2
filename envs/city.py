"""A city street like KITTI's tracking sequences: highway-env's road network and IDM
vehicles, signalised junctions, parked cars, pedestrians on the pavements, cyclists.

The street runs along highway-env's x axis with one lane each way; cross streets (one lane
each way) meet it at junctions a seeded block length apart, each with a fixed-time signal
plan (:mod:`envs.signals`) whose stop lines hold IDM traffic, the IDM ego included, so
queues form and the ego stops. Cyclists are IDM vehicles with a cyclist's size and speed
on the carriageway: traffic queues behind them instead of driving through them.
Pedestrians (:class:`envs.city_people.CityWalker`) walk or stand on the pavements, alone
or in groups, and cross the street at the junctions while their crossing is red for
traffic.

Every parameter is a key of ``default_config()["city"]`` (:data:`CITY_DEFAULTS`), with a
one-line source where the number comes from KITTI; every draw comes from the env's seeded
generator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import RoadNetwork

from envs.city_people import place_pedestrians
from envs.config import VRU_TYPES, merge_config
from envs.lidar_env import LidarTrafficEnv
from envs.signals import CROSS, MAIN, SignalPlan, SignalRoad, StopLine
from envs.traffic import TrafficIDMVehicle, draw_size, set_vehicle_size
from envs.world import STATIC_WORLD, TrafficWorld
from flowmot.errors import InputError

LANE_WIDTH = 3.5  # [m] one urban lane
STREET_LENGTH = 560.0  # [m] the main street
CROSS_LENGTH = 160.0  # [m] each cross street, centred on the main street
LANE_END = 2.0  # [m] a vehicle this close to its lane's end leaves the map
TRAFFIC_WINDOW = (130.0, 330.0)  # [m] traffic is placed this far behind and ahead of the ego
CROSSWALK = 2.5  # [m] from the junction box's edge to the crosswalk's centre line
NO_PARKING = 5.0  # [m] from a cross street's edge (German traffic rules, StVO section 12)
STOP_SETBACK = 5.0  # [m] from the junction box's edge to the stop line
SPAWN_CLEARANCE = STOP_SETBACK + 3.5  # [m] beyond the box: no vehicle starts over a line
EGO_START_X = 150.0  # [m] the ego starts before the first junction beyond this

# name: (default, low, high, unit and source). Ranges are what validate_city accepts; "fit:"
# marks a value calibrated with flowmot label-stats against KITTI's train labels.
CITY_DEFAULTS: dict[str, tuple[float, float, float, str]] = {
    "block_length_min": (70.0, 20.0, 500.0, "[m] junction spacing, drawn uniform"),
    "block_length_max": (130.0, 20.0, 500.0, "[m] (chosen: inner-city blocks, not from KITTI)"),
    "speed_limit": (13.9, 1.0, 30.0, "[m/s] 50 km/h, the German urban limit (KITTI: Karlsruhe)"),
    "ego_target_speed": (12.5, 0.0, 30.0, "[m/s] KITTI train: Car step p90 1.35 m at 10 Hz"),
    "ego_start_to_line_min": (3.0, 3.0, 60.0, "[m] the ego starts this far before a stop line"),
    "ego_start_to_line_max": (25.0, 3.0, 60.0, "[m] (drawn uniform; fit: KITTI Ped range 14.8 m)"),
    "ego_red_share": (0.4, 0.0, 1.0, "[] episodes starting at the ego light's red (fit: Ped step)"),
    "ego_red_left_min": (14.0, 0.0, 200.0, "[s] of that red left at the start, drawn uniform: the"),
    "ego_red_left_max": (26.0, 0.0, 200.0, "[s] crossers walk in front (fit: KITTI Ped step 0.17)"),
    "ego_green_left_min": (10.0, 0.0, 200.0, "[s] otherwise green left at the start, drawn"),
    "ego_green_left_max": (25.0, 0.0, 200.0, "[s] uniform (fit: KITTI Car step median 0.72 m)"),
    "green_pedestrian_scale": (0.3, 0.0, 1.0, "[] pedestrians' density where the ego's light is"),
    # green, times the red episodes' (fit: KITTI Ped step median 0.17 m: its people are
    # seen mostly while its ego waits among them)
    "cyclist_ahead_share": (0.15, 0.0, 1.0, "[] (fit: KITTI Cyclist step median 0.21 m)"),
    "cyclist_ahead_min": (10.0, 5.0, 100.0, "[m] its start ahead of the ego, drawn uniform"),
    "cyclist_ahead_max": (30.0, 5.0, 100.0, "[m] (fit: KITTI Cyclist range median 23.9 m)"),
    "traffic_speed_min": (0.6, 0.1, 1.5, "[] vehicles' target speed / speed limit, drawn"),
    "traffic_speed_max": (1.0, 0.1, 1.5, "[] uniform (KITTI train: Car step p90 1.35 m)"),
    "vehicles_per_km": (35.0, 0.0, 150.0, "[1/km] a lane (fit: KITTI Car range median 29.3 m)"),
    "cross_vehicles_per_km": (25.0, 0.0, 150.0, "[1/km] per lane of a cross street"),
    "cyclists_per_km": (0.7, 0.0, 60.0, "[1/km] per lane (fit: KITTI train 0.13 Cyclists a frame)"),
    "cyclist_speed_min": (3.0, 0.5, 15.0, "[m/s] riding speed, drawn uniform"),
    "cyclist_speed_max": (6.0, 0.5, 15.0, "[m/s] (KITTI train: Cyclist step median 0.21 m)"),
    "signal_cycle": (60.0, 10.0, 240.0, "[s] fixed-time cycle"),
    "signal_main_share": (0.55, 0.05, 0.95, "[] share of the green time given to the main street"),
    "signal_amber": (3.0, 0.0, 10.0, "[s] amber (German guideline for 50 km/h)"),
    "signal_all_red": (2.0, 0.0, 10.0, "[s] all-red clearance"),
    "parking_run_mean": (40.0, 1.0, 1000.0, "[m] a kerb's stretch of parking, exponential"),
    "parking_break_mean": (15.0, 1.0, 1000.0, "[m] a break (fit: KITTI Car occluded-0 0.47)"),
    "walkers_per_100m": (0.2, 0.0, 20.0, "[1/100 m] walking (fit: KITTI 0.34 Peds a frame)"),
    "standers_per_100m": (0.07, 0.0, 20.0, "[1/100 m] standing (fit as walkers)"),
    "groups_per_100m": (0.03, 0.0, 10.0, "[1/100 m] groups of 2-4 on a pavement"),
    "crossers_per_junction": (1.2, 0.0, 12.0, "[] at the junction ahead (fit: KITTI 0.34 Peds)"),
    "pedestrian_reach": (20.0, 10.0, 300.0, "[m] about the junction ahead (fit: Ped p90 30 m)"),
    "walk_speed_min": (1.0, 0.1, 3.0, "[m/s] walking speed, drawn uniform"),
    "walk_speed_max": (1.8, 0.1, 3.0, "[m/s] (KITTI train: Pedestrian step median 0.17 m)"),
}
# Moving and parked vehicles: KITTI train labels hold 4.49 Cars, 0.51 Vans and 0.24 Trucks a
# labelled frame (flowmot label-stats --category Van --category Truck); the towns' sizes
CITY_VEHICLE_TYPES: dict[str, dict[str, Any]] = {
    "Car": {"p": 0.86, "lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"},
    "Van": {"p": 0.10, "lwh": (5.1, 1.95, 2.2), "spread": 0.06, "shape": "van"},
    "Truck": {"p": 0.04, "lwh": (6.5, 2.4, 3.0), "spread": 0.06, "shape": "truck"},
}
# the densities a pavement can hold: one walker a metre and a half of pavement
PAVEMENT_CAPACITY = 65.0  # [1/100 m] walkers + standers + 3 x groups


def default_city() -> dict[str, float]:
    """The city keys' defaults (``default_config()["city"]``)."""
    return {k: v[0] for k, v in CITY_DEFAULTS.items()}


def validate_city(city: dict[str, Any]) -> dict[str, float]:
    """The city keys, checked: each a number in its range, min <= max, the pavement's
    capacity not exceeded.

    Raises:
        InputError: one line naming the key and its valid range.
    """
    unknown = sorted(set(city) - set(CITY_DEFAULTS))
    if unknown:
        raise InputError(f"unknown city key {unknown[0]!r}; valid: {', '.join(CITY_DEFAULTS)}")
    out = {**default_city(), **city}
    for key, (_, low, high, unit) in CITY_DEFAULTS.items():
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not low <= float(value) <= high:
            raise InputError(f"city.{key} must be in [{low:g}, {high:g}] "
                             f"{unit.split(']')[0]}], got {value!r}")
        out[key] = float(value)
    for lo, hi in (("block_length_min", "block_length_max"),
                   ("ego_start_to_line_min", "ego_start_to_line_max"),
                   ("cyclist_ahead_min", "cyclist_ahead_max"),
                   ("ego_red_left_min", "ego_red_left_max"),
                   ("ego_green_left_min", "ego_green_left_max"),
                   ("traffic_speed_min", "traffic_speed_max"),
                   ("cyclist_speed_min", "cyclist_speed_max"),
                   ("walk_speed_min", "walk_speed_max")):
        if out[lo] > out[hi]:
            raise InputError(f"city.{lo} ({out[lo]:g}) must be <= city.{hi} ({out[hi]:g})")
    load = out["walkers_per_100m"] + out["standers_per_100m"] + 3 * out["groups_per_100m"]
    if load > PAVEMENT_CAPACITY:
        raise InputError(f"city: walkers_per_100m + standers_per_100m + 3 x groups_per_100m "
                         f"is {load:g}, more pedestrians than the pavement holds (valid: "
                         f"<= {PAVEMENT_CAPACITY:g} per 100 m)")
    return out


def city_range(city: dict[str, float], name: str) -> tuple[float, float]:
    """``(city[name + "_min"], city[name + "_max"])``."""
    return city[f"{name}_min"], city[f"{name}_max"]


class CityIDMVehicle(TrafficIDMVehicle):
    """IDM vehicle of the city (its own class, so the city's constants stay its own): no
    lane changes on a one-lane-each-way street."""


class CityCyclist(CityIDMVehicle):
    """A cyclist riding in the lane: IDM at a cyclist's speed, labelled ``Cyclist``."""


@dataclass(frozen=True)
class Junction:
    """A junction at ``x`` [m] along the main street with its signal plan."""

    x: float
    plan: SignalPlan


class CityTraffic(AbstractEnv):
    """highway-env environment of the city street (see module doc). Its config carries the
    ``city`` keys (:data:`CITY_DEFAULTS`) besides highway-env's own."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({
            "action": {"type": "DiscreteMetaAction", "target_speeds": [0.0, 5.0, 10.0, 14.0]},
            "city": default_city(),
            "collision_reward": -1.0,
            "speed_reward": 0.4,
        })
        return config

    # ---------------------------------------------------------------- highway-env API
    def _reset(self) -> None:
        city = validate_city(self.config["city"])
        self.junctions = self._make_junctions(city)
        self._set_ego_light(city)
        self._make_road(city)
        self._make_vehicles(city)

    def _rewards(self, action: Any) -> dict[str, float]:
        limit = float(self.config["city"].get("speed_limit", 13.9))
        return {"collision_reward": float(self.vehicle.crashed),
                "speed_reward": float(np.clip(self.vehicle.speed / limit, 0.0, 1.0))}

    def _reward(self, action: Any) -> float:
        return sum(self.config[k] * v for k, v in self._rewards(action).items())

    def _is_terminated(self) -> bool:
        return bool(self.vehicle.crashed)

    def _is_truncated(self) -> bool:
        return False

    def step(self, action: Any):
        """highway-env's step, after the vehicles that drove off their lane's end (off the
        map: IDM sees no leader there) have left the road; the ego stays."""
        self.road.vehicles = [
            v for v in self.road.vehicles if v is self.vehicle
            or v.lane.local_coordinates(v.position)[0] < float(v.lane.length) - LANE_END]
        return super().step(action)

    # ---------------------------------------------------------------- the street
    def _make_junctions(self, city: dict[str, float]) -> list[Junction]:
        rng = self.np_random
        green = city["signal_cycle"] - 2 * (city["signal_amber"] + city["signal_all_red"])
        if green <= 2.0:
            least = city["signal_cycle"] - green + 2.0
            raise InputError(f"city.signal_cycle ({city['signal_cycle']:g} s) leaves no green "
                             f"after amber and all-red (valid: > {least:g} s)")
        x = float(rng.uniform(40.0, city["block_length_max"]))
        junctions = []
        while x < STREET_LENGTH - 40.0:
            plan = SignalPlan(green * city["signal_main_share"],
                              green * (1 - city["signal_main_share"]),
                              city["signal_amber"], city["signal_all_red"],
                              float(rng.uniform(0.0, city["signal_cycle"])))
            junctions.append(Junction(x, plan))
            x += float(rng.uniform(city["block_length_min"], city["block_length_max"]))
        return junctions

    def _set_ego_light(self, city: dict[str, float]) -> None:
        """The two kinds of episode, by the ego's first light: in a seeded share
        ``ego_red_share`` it shows red at the start, ``ego_red_left`` seconds before its
        green (the ego waits at the line while the crossers walk in front of it), in the
        others green with ``ego_green_left`` seconds left (the ego drives through)."""
        rng = self.np_random
        self.ego_red = False
        k = next((k for k, j in enumerate(self.junctions) if j.x > EGO_START_X), None)
        if k is None:  # no junction ahead of the ego (blocks longer than the street)
            return
        plan = self.junctions[k].plan
        red = plan.cycle - plan.main_green - plan.amber  # the main street's red [s]
        kind, longest = ("red", red) if rng.uniform() < city["ego_red_share"] \
            else ("green", plan.main_green)
        if city[f"ego_{kind}_left_max"] > longest:
            raise InputError(f"city.ego_{kind}_left_max ({city[f'ego_{kind}_left_max']:g} s) "
                             f"exceeds the main street's {kind} (valid: <= {longest:g} s)")
        self.ego_red = kind == "red"
        left = float(rng.uniform(*city_range(city, f"ego_{kind}_left")))
        start = -left if kind == "red" else plan.main_green - left  # into main's cycle at 0
        self.junctions[k] = Junction(self.junctions[k].x,
                                     replace(plan, offset=start % plan.cycle))

    def _make_road(self, city: dict[str, float]) -> None:
        net = RoadNetwork()
        w, length, half = LANE_WIDTH, STREET_LENGTH, CROSS_LENGTH / 2
        limit = city["speed_limit"]
        edge, centre = LineType.CONTINUOUS_LINE, LineType.STRIPED
        net.add_lane("w", "e", StraightLane([0, w / 2], [length, w / 2], width=w,
                                            line_types=(centre, edge), speed_limit=limit))
        net.add_lane("E", "W", StraightLane([length, -w / 2], [0, -w / 2], width=w,
                                            line_types=(centre, edge), speed_limit=limit))
        lines = []
        setback = w + STOP_SETBACK  # from the junction's centre to the stop line
        for j, junction in enumerate(self.junctions):
            x = junction.x
            net.add_lane(f"n{j}", f"s{j}", StraightLane([x - w / 2, -half], [x - w / 2, half],
                                                        width=w, line_types=(centre, edge),
                                                        speed_limit=limit))
            net.add_lane(f"S{j}", f"N{j}", StraightLane([x + w / 2, half], [x + w / 2, -half],
                                                        width=w, line_types=(centre, edge),
                                                        speed_limit=limit))
            lines += [StopLine(("w", "e", 0), x - setback, junction.plan, MAIN),
                      StopLine(("E", "W", 0), length - x - setback, junction.plan, MAIN),
                      StopLine((f"n{j}", f"s{j}", 0), half - setback, junction.plan, CROSS),
                      StopLine((f"S{j}", f"N{j}", 0), half - setback, junction.plan, CROSS)]
        self.road = SignalRoad(network=net, np_random=self.np_random,
                               record_history=self.config["show_trajectories"],
                               stop_lines=tuple(lines))
        self.road.junctions = tuple(self.junctions)  # for the pedestrians' crosswalks
        self.road.ego_red = self.ego_red  # the episode's kind, for the pedestrians' density

    def _in_junction(self, lane_index: tuple, s: float, margin: float) -> bool:
        """A vehicle centred at ``s`` on the lane would stand within ``margin`` of a box."""
        lane = self.road.network.get_lane(lane_index)
        x, y = lane.position(s, 0.0)
        reach = LANE_WIDTH + margin
        return any(abs(x - j.x) < reach and abs(y) < reach for j in self.junctions)

    def _make_vehicles(self, city: dict[str, float]) -> None:
        """The ego on the eastbound lane, then traffic and cyclists on every lane, each
        vehicle placed upstream of the one before with a seeded gap and started no faster
        than it can stop behind its leader or a red line."""
        rng = self.np_random
        road = self.road
        ego_lane = road.network.get_lane(("w", "e", 0))
        ahead = [j.x for j in self.junctions if j.x > EGO_START_X] or [STREET_LENGTH / 2]
        s_ego = ahead[0] - LANE_WIDTH - STOP_SETBACK - float(rng.uniform(
            *city_range(city, "ego_start_to_line")))
        ego = self.action_type.vehicle_class(road, ego_lane.position(s_ego, 0.0),
                                             heading=ego_lane.heading_at(s_ego), speed=0.0)
        ego.target_speed = city["ego_target_speed"]
        road.vehicles.append(ego)
        self.vehicle = ego
        npc = utils.class_from_path(self.config["other_vehicles_type"])
        if rng.uniform() < city["cyclist_ahead_share"]:
            s = s_ego + float(rng.uniform(*city_range(city, "cyclist_ahead")))
            while self._in_junction(("w", "e", 0), s, SPAWN_CLEARANCE):
                s += 1.0  # not over a line: just beyond the junction instead
            self._add_cyclist(ego_lane, ("w", "e", 0), s, city)
        behind, ahead = TRAFFIC_WINDOW
        x_lo, x_hi = s_ego - behind, s_ego + ahead
        self._fill_lane(("w", "e", 0), city["vehicles_per_km"], city, npc, (x_lo, x_hi))
        self._fill_lane(("E", "W", 0), city["vehicles_per_km"], city, npc,
                        (STREET_LENGTH - x_hi, STREET_LENGTH - x_lo))
        for j, junction in enumerate(self.junctions):
            if x_lo <= junction.x <= x_hi:
                for index in ((f"n{j}", f"s{j}", 0), (f"S{j}", f"N{j}", 0)):
                    self._fill_lane(index, city["cross_vehicles_per_km"], city, npc,
                                    (0.0, CROSS_LENGTH))
        for vehicle in road.vehicles:
            vehicle.speed = self._safe_speed(vehicle)

    def _fill_lane(self, index: tuple, per_km: float, city: dict[str, float], npc: type,
                   s_range: tuple[float, float]) -> None:
        """Vehicles and cyclists along one lane within ``s_range``: exponential gaps (a
        Poisson stream) of mean ``1000 / (per_km + cyclists_per_km)`` metres beyond a 7 m
        jam spacing."""
        rng = self.np_random
        lane = self.road.network.get_lane(index)
        rate = per_km + city["cyclists_per_km"]
        if rate <= 0:
            return
        cyclist_share = city["cyclists_per_km"] / rate
        occupied = [self.road.network.get_lane(index).local_coordinates(v.position)[0]
                    for v in self.road.vehicles if v.lane_index == index]
        low, high = max(5.0, s_range[0]), min(float(lane.length) - 5.0, s_range[1])
        s = high + 7.0
        while s > low:
            s -= 7.0 + float(rng.exponential(1000.0 / rate))
            if s < low or self._in_junction(index, s, SPAWN_CLEARANCE) \
                    or any(abs(s - o) < 8.0 for o in occupied):
                continue
            if rng.uniform() < cyclist_share:
                self._add_cyclist(lane, index, s, city)
                continue
            vehicle = npc(self.road, lane.position(s, 0.0), heading=lane.heading_at(s),
                          speed=0.0, target_lane_index=index)
            vehicle.enable_lane_change = False
            vehicle.target_speed = float(rng.uniform(*city_range(city, "traffic_speed"))) \
                    * city["speed_limit"]
            self.road.vehicles.append(vehicle)

    def _add_cyclist(self, lane: Any, index: tuple, s: float, city: dict[str, float]) -> None:
        """A cyclist at ``s`` on a lane, its size and speed drawn (VRU_TYPES' Cyclist)."""
        rng = self.np_random
        if self._in_junction(index, s, SPAWN_CLEARANCE) or any(
                v.lane_index == index and abs(lane.local_coordinates(v.position)[0] - s) < 8.0
                for v in self.road.vehicles):
            return
        cyclist = CityCyclist(self.road, lane.position(s, 0.0), heading=lane.heading_at(s),
                              speed=0.0, target_lane_index=index)
        cyclist.enable_lane_change = False
        cyclist.target_speed = float(rng.uniform(*city_range(city, "cyclist_speed")))
        cyclist.lwh = draw_size(rng, VRU_TYPES["Cyclist"])
        set_vehicle_size(cyclist, cyclist.lwh[0], cyclist.lwh[1])
        self.road.vehicles.append(cyclist)

    def _safe_speed(self, vehicle: Any) -> float:
        """The start speed: the target speed, capped so that braking at 3 m/s^2 stops the
        vehicle 2 m short of its leader or of a line that is not green."""
        lane_index = vehicle.lane_index
        lane = self.road.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0] + vehicle.LENGTH / 2
        gaps = [lane.local_coordinates(o.position)[0] - o.LENGTH / 2 - s
                for o in self.road.vehicles if o is not vehicle and o.lane_index == lane_index]
        gaps = [g for g in gaps if g > -1.0]
        line, gap_line = self.road.next_line(vehicle)
        if line is not None and self.road.state(line) != "green":
            gaps.append(gap_line)
        gap = min(gaps, default=np.inf) - 2.0
        limit = np.sqrt(2 * 3.0 * max(gap, 0.0))
        return float(min(vehicle.target_speed, limit))


class CityWorld(TrafficWorld):
    """:class:`~envs.world.TrafficWorld` of the city: cyclists are labelled as such and
    the pavements get their pedestrians (:mod:`envs.city_people`)."""

    def adopt_vehicles(self, vehicles: list[Any], ego: Any, on_new: Any = None) -> None:
        for vehicle in vehicles:
            if isinstance(vehicle, CityCyclist) and vehicle not in self._ids:
                self._ids[vehicle] = self.next_id
                self._sizes[self.next_id] = ("Cyclist", np.asarray(vehicle.lwh), "cyclist")
                self.next_id += 1
                if on_new is not None:
                    on_new(vehicle)
        super().adopt_vehicles(vehicles, ego, on_new)

    def decorate(self, road: Any, ego: Any) -> None:
        super().decorate(road, ego)
        city = validate_city(self.config["traffic"].get("city", {}))
        runs = _ParkingRuns(self.rng, city["parking_run_mean"], city["parking_break_mean"])
        self.parked = [p for p in self.parked
                       if not _near_junction(p.box_world, road) and runs.parks(p.box_world, road)]
        self.agents.extend(place_pedestrians(self, road, ego, city, LANE_WIDTH, CROSSWALK))


class _ParkingRuns:
    """Stretches of each kerb where cars park (a seeded alternating renewal process of
    exponential run and break lengths, drawn when a kerb is first asked about): parked
    cars stand in rows, bumper to bumper where the slots are full, with driveways and
    no-parking stretches between the rows."""

    def __init__(self, rng: np.random.Generator, run_mean: float, break_mean: float):
        self.rng, self.means = rng, (run_mean, break_mean)
        self.kerbs: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def parks(self, box_world: np.ndarray, road: Any) -> bool:
        """The parked car's centre lies in a run of its kerb."""
        x, y = float(box_world[0]), -float(box_world[1])  # world -> highway-env plane
        if abs(y) < LANE_WIDTH + NO_PARKING:  # the main street: kerbs by side, along x
            kerb, s = ("main", y > 0), x
        else:  # a cross street: kerbs by junction and side, along y
            j = min(range(len(road.junctions)), key=lambda k: abs(road.junctions[k].x - x))
            kerb, s = ("cross", j, x > road.junctions[j].x), y
        if kerb not in self.kerbs:
            self.kerbs[kerb] = self._draw()
        starts, parking = self.kerbs[kerb]
        return bool(parking[np.searchsorted(starts, s, side="right") - 1])

    def _draw(self) -> tuple[np.ndarray, np.ndarray]:
        """Segment starts from -STREET_LENGTH on, and whether each is a run of parking."""
        run, gap = self.means
        state = bool(self.rng.uniform() < run / (run + gap))
        starts, parking, s = [-STREET_LENGTH], [state], -STREET_LENGTH
        while s < 2 * STREET_LENGTH:
            s += float(self.rng.exponential(run if state else gap))
            state = not state
            starts.append(s)
            parking.append(state)
        return np.asarray(starts), np.asarray(parking)


def _near_junction(box_world: np.ndarray, road: Any) -> bool:
    """A parked car within :data:`NO_PARKING` of a cross street's edge (German traffic
    rules forbid parking within 5 m of a junction; it keeps the corners in view)."""
    x = float(box_world[0])
    reach = LANE_WIDTH + NO_PARKING + float(box_world[3]) / 2
    return any(abs(x - j.x) < reach for j in getattr(road, "junctions", ()))


class CityLidarEnv(LidarTrafficEnv):
    """A KITTI-like city street: junctions with signals, parked cars both sides,
    pedestrians on the pavements, cyclists in the lane, an ego that stops at red.
    Registered in :data:`envs.scenarios.SCENARIOS`, which makes its twin
    ``CityDriveEnv``."""

    scenario = "city"
    traffic_path = "envs.city:CityTraffic"
    npc_class = "envs.city.CityIDMVehicle"
    world_class = CityWorld

    @classmethod
    def make_config(cls, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """The base class's checked config, its ``traffic.city`` keys checked too
        (:func:`validate_city`)."""
        config = super().make_config(overrides)
        config["traffic"]["city"] = validate_city(config["traffic"].get("city", {}))
        return config

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {
            "vehicle_types": CITY_VEHICLE_TYPES,
            "ego_lane_change": False,
            "guard_rails": False,
            "parked_density": 0.6,  # in runs (parking_run_mean); fit: KITTI Car range median
            "building_setback": 7.0,  # [m] facades just behind the pavement
            **STATIC_WORLD["city"],  # row houses and garden walls (docs/lidar_sim.md)
            "pedestrians": 0, "cyclists": 0, "crossing_pedestrians": 0,  # ours: city keys
            "traffic": {"city": default_city()},
        })
