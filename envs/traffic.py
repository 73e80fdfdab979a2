"""highway-env traffic: vehicle classes, speeds, sizes, and the frame conversion.

highway-env's world is left-handed seen with z up: +y points to the right of
the travel direction and headings turn clockwise (reference §1). Our world is
right-handed: ``x_world = x_hw``, ``y_world = -y_hw``, ``yaw_world =
-heading_hw``. That conversion happens here and nowhere else
(:func:`hw_to_world_xy`, :func:`hw_to_world_yaw`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env import utils as hw_utils
from highway_env.envs.common.observation import ObservationType
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

from flowmot.boxes import wrap_angle


class TrafficIDMVehicle(IDMVehicle):
    """IDM/MOBIL vehicle whose speed cap follows the speed scale (highway-env caps at 40 m/s)
    and that never reverses (highway-env's IDM brakes through zero to -40 m/s)."""

    MAX_SPEED = 80.0  # [m/s]
    MIN_SPEED = 0.0  # [m/s]

    def handle_collisions(self, other: Any, dt: float = 0) -> None:
        """highway-env's collision check of a pair, after its bounding-circle rejection done
        in plain floats: highway-env's own test (``np.linalg.norm`` of the gap against the
        half diagonals plus this vehicle's travel) rejects the same pairs, which then change
        nothing; only the pairs within the circles, grown by a relative and absolute 1e-9
        (beyond either test's rounding), go through it. The road checks every pair of
        vehicles each simulation step, ~500 on a highway, nearly all far apart."""
        p, q = self.position, other.position
        reach = (self.diagonal + other.diagonal) / 2 + self.speed * dt
        if math.hypot(q[0] - p[0], q[1] - p[1]) > reach + abs(reach) * 1e-9 + 1e-9:
            return
        super().handle_collisions(other, dt)


class IntersectionIDMVehicle(TrafficIDMVehicle):
    """Separate class for intersection-v0, which rewrites its vehicle class's IDM constants."""


class NoObservation(ObservationType):
    """highway-env observation type that observes nothing: ours come from the LiDAR and
    the object table, and highway-env's Kinematics costs ~10 ms a step."""

    def space(self) -> spaces.Space:
        return spaces.Box(0.0, 0.0, shape=(0,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        return np.zeros(0, dtype=np.float32)


class NeighbourTableRoad:
    """A road (mixin before highway-env's road class) that answers ``neighbour_vehicles``
    during ``act()`` from per-lane tables: highway-env's search projects every vehicle on
    the lane for each of the ~3 searches of every vehicle (IDM and MOBIL), ~10^3 lane
    projections a step on a highway; positions do not move while the vehicles decide, so
    each (lane, vehicle) projection is made once per ``act()`` here. The answers are
    highway-env's: the same projections and the same choice among them (tested against
    its method)."""

    _lane_tables: dict[int, list] | None = None
    _others: list = []
    _count = 0

    def act(self) -> None:
        self._others = [v for v in self.vehicles + self.objects if not isinstance(v, Landmark)]
        self._count = len(self.vehicles) + len(self.objects)
        self._lane_tables = {}
        try:
            super().act()
        finally:
            self._lane_tables, self._others = None, []

    def _lane_table(self, lane: Any) -> list:
        """Per vehicle of ``_others``: its longitudinal coordinate on ``lane``, None where it
        is not on the lane (1 m margin, as highway-env searches)."""
        table = self._lane_tables.get(id(lane))
        if table is None:
            table = []
            for v in self._others:
                s_v, lat_v = lane.local_coordinates(v.position)
                table.append(s_v if lane.on_lane(v.position, s_v, lat_v, margin=1) else None)
            self._lane_tables[id(lane)] = table
        return table

    def neighbour_vehicles(self, vehicle: Any, lane_index: Any = None) -> tuple[Any, Any]:
        """highway-env's ``Road.neighbour_vehicles`` (the same answer) from the lane table
        while ``act()`` runs: of the other vehicles and objects on the lane (Landmarks
        aside), the one nearest at or ahead of ``vehicle``'s coordinate (of equals, the
        last listed) and the one nearest behind it (of equals, the first listed). Outside
        ``act()``, after the road's vehicles changed, or with
        ``neighbour_vehicles_connected_lanes`` (a search over several lanes, which no
        scenario here turns on) highway-env's own search answers."""
        if self._lane_tables is None or self._count != len(self.vehicles) + len(self.objects) \
                or self.neighbour_vehicles_connected_lanes:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        ahead = behind = None  # (coordinate on the lane, vehicle)
        for other, s_other in zip(self._others, self._lane_table(lane), strict=True):
            if s_other is None or other is vehicle:
                continue
            if s_other >= s:
                if ahead is None or s_other <= ahead[0]:
                    ahead = (s_other, other)
            elif behind is None or s_other > behind[0]:
                behind = (s_other, other)
        return (None if ahead is None else ahead[1]), (None if behind is None else behind[1])


_ROAD_CLASSES: dict[type, type] = {}


def neighbour_table_road(road_class: type) -> type:
    """:class:`NeighbourTableRoad` over ``road_class``, made once per class."""
    if road_class not in _ROAD_CLASSES:
        _ROAD_CLASSES[road_class] = (road_class if issubclass(road_class, NeighbourTableRoad)
                                     else type(f"Table{road_class.__name__}",
                                               (NeighbourTableRoad, road_class),
                                               {"__module__": __name__}))
    return _ROAD_CLASSES[road_class]


class TrafficMixin:
    """Our changes to a highway-env environment, as overrides in a subclass (no method is
    replaced on an instance): no observation, highway-env's reward and info only when
    its RL vehicle drives the ego (``rl_ego``; they read attributes an autopilot lacks), and
    the scenario's road made a :class:`NeighbourTableRoad` of its own class (its class is
    swapped once it is built: each scenario builds its road itself)."""

    rl_ego: bool = True

    def _reset(self) -> None:
        super()._reset()
        if self.road is not None:
            self.road.__class__ = neighbour_table_road(type(self.road))

    def define_spaces(self) -> None:
        super().define_spaces()
        self.observation_type = NoObservation(self)
        self.observation_space = self.observation_type.space()

    def _reward(self, action: Any) -> float:
        return float(super()._reward(action)) if self.rl_ego else 0.0

    def _info(self, obs: Any, action: Any = None) -> dict:
        return super()._info(obs, action) if self.rl_ego else {}


_TRAFFIC_CLASSES: dict[str, type] = {}


def traffic_class(path: str) -> type:
    """Our subclass (:class:`TrafficMixin` first) of the highway-env class at ``path``
    (``module:Class``), made once per class."""
    if path not in _TRAFFIC_CLASSES:
        base = hw_utils.class_from_path(path.replace(":", "."))
        _TRAFFIC_CLASSES[path] = type(f"Lidar{base.__name__}", (TrafficMixin, base),
                                      {"__module__": __name__})
    return _TRAFFIC_CLASSES[path]


def hw_to_world_xy(xy_hw: np.ndarray) -> np.ndarray:
    """highway-env plane coordinates -> right-handed world ``(.., 2)`` (y flips)."""
    xy = np.array(xy_hw, dtype=np.float64, copy=True)
    xy[..., 1] = -xy[..., 1]
    return xy


def hw_to_world_yaw(heading_hw: np.ndarray | float) -> np.ndarray | float:
    """highway-env heading (clockwise) -> world yaw (counter-clockwise), wrapped."""
    return wrap_angle(-np.asarray(heading_hw, dtype=np.float64))


def scale_lane_speeds(road: Any, scale: float) -> None:
    """Multiply every lane's speed limit by ``scale`` (lanes without a limit stay free)."""
    for lane in road.network.lanes_list():
        if lane.speed_limit is not None:
            lane.speed_limit = float(lane.speed_limit) * scale


def scale_vehicle_speed(vehicle: Vehicle, scale: float) -> None:
    """Multiply a vehicle's current and target speed by ``scale``."""
    vehicle.speed = float(vehicle.speed) * scale
    if getattr(vehicle, "target_speed", None) is not None:
        vehicle.target_speed = float(vehicle.target_speed) * scale
    if hasattr(vehicle, "target_speeds"):  # MDPVehicle (RL-controlled ego)
        vehicle.target_speeds = np.asarray(vehicle.target_speeds, dtype=np.float64) * scale


def set_vehicle_size(vehicle: Vehicle, length: float, width: float) -> None:
    """Give one vehicle its own footprint (highway-env uses 5 x 2 m for all)."""
    vehicle.LENGTH = float(length)
    vehicle.WIDTH = float(width)
    vehicle.diagonal = float(np.hypot(length, width))


def draw_vehicle_type(
    rng: np.random.Generator, vehicle_types: dict[str, dict[str, Any]]
) -> tuple[str, np.ndarray, str]:
    """Draw a category and its (l, w, h) size [m] from ``vehicle_types``."""
    names = list(vehicle_types)
    probs = np.array([float(vehicle_types[n]["p"]) for n in names])
    name = names[int(rng.choice(len(names), p=probs / probs.sum()))]
    return name, draw_size(rng, vehicle_types[name]), vehicle_types[name]["shape"]


def draw_size(rng: np.random.Generator, spec: dict[str, Any]) -> np.ndarray:
    """(l, w, h) [m]: the type's mean size times a clipped normal factor per axis."""
    factor = 1.0 + np.clip(rng.normal(0.0, float(spec["spread"]), 3), -0.25, 0.25)
    return np.asarray(spec["lwh"], dtype=np.float64) * factor


def make_ego(env: Any, controller: str, lane_change: bool) -> Vehicle:
    """Replace the scenario's ego by an IDM autopilot or a constant-speed vehicle.

    ``"idm"``: an IDM/MOBIL vehicle on the same route (the MDP ego on IDLE
    crashes within seconds, reference §2). ``"constant"``: a plain kinematic
    vehicle keeping speed and heading (for controlled tests). ``"action"``:
    leave highway-env's RL-controlled vehicle in place.
    """
    old = env.vehicle
    if controller == "action":
        return old
    if controller == "idm":
        new = TrafficIDMVehicle.create_from(old)
        new.enable_lane_change = bool(lane_change)
    else:
        new = Vehicle(old.road, old.position, heading=old.heading, speed=old.speed)
    road = env.road
    road.vehicles[road.vehicles.index(old)] = new
    env.controlled_vehicles = [new]
    return new
