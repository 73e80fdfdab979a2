"""The objects of one episode, in the right-handed world frame.

:class:`TrafficWorld` wraps a highway-env environment and adds what it lacks:
per-vehicle categories and 3D sizes, stable track ids, parked cars, guard
rails and scripted pedestrians/cyclists. :meth:`TrafficWorld.objects`
returns the labelled objects of the current instant as arrays in the world
frame (x, -y of highway-env; z up; ground at z = 0).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from envs import roadside
from envs.agents import ScriptedAgent, draw_agent_speed
from envs.config import VRU_TYPES
from envs.traffic import (
    draw_size,
    draw_vehicle_type,
    hw_to_world_xy,
    hw_to_world_yaw,
    set_vehicle_size,
)

EGO_TRACK_ID = 0
BUILDING_SLOT = 18.0  # [m] frontage slot along the road edge
# The static world of a scene where it differs from the base scene's: the scene's
# default_config merges its entry. City: row houses (frontages 15-17.5 m of every 18 m
# slot, 90 % built) and garden walls in 80 % of the slots behind the sidewalk, chosen by
# `flowmot scan-stats` against the real KITTI raw sample, whose upper lasers return on
# ~99 % of their side rays and whose low clutter is 0.60 of the points (docs/lidar_sim.md).
STATIC_WORLD: dict[str, dict[str, float]] = {
    "city": {"building_density": 0.9, "building_frontage_min": 15.0,
             "building_frontage_max": 17.5, "garden_walls": 1.0},
}


@dataclass
class ObjectTable:
    """Labelled objects at one instant, world frame.

    Attributes:
        track_ids: ``(M,)`` int64, stable for the episode.
        categories: KITTI names.
        boxes_world: ``(M, 7)`` centre boxes ``[x, y, z, l, w, h, yaw]``.
        velocities_world: ``(M, 3)`` [m/s].
        shapes: lidar_sim shape names.
    """

    track_ids: np.ndarray
    categories: list[str]
    boxes_world: np.ndarray
    velocities_world: np.ndarray
    shapes: list[str]

    def __len__(self) -> int:
        return len(self.track_ids)


@dataclass
class StaticObject:
    """A parked vehicle."""

    track_id: int
    category: str
    box_world: np.ndarray
    shape: str


@dataclass
class TrafficWorld:
    """State added on top of a highway-env env for one episode (see module doc)."""

    config: dict[str, Any]
    rng: np.random.Generator
    speed_scale: float
    parked: list[StaticObject] = field(default_factory=list)
    agents: list[ScriptedAgent] = field(default_factory=list)
    rail_polylines_world: list[np.ndarray] = field(default_factory=list)
    buildings_world: list[np.ndarray] = field(default_factory=list)
    clutter: roadside.Clutter | None = None  # sidewalks, poles, signs, vegetation
    next_id: int = EGO_TRACK_ID + 1
    _sizes: dict[int, tuple[str, np.ndarray, str]] = field(default_factory=dict)
    # our own id mapping: nothing is stored on highway-env's objects
    _ids: weakref.WeakKeyDictionary = field(default_factory=weakref.WeakKeyDictionary)
    _lane_ids: dict[int, Any] = field(default_factory=dict)

    def track_id(self, vehicle: Any) -> int | None:
        """The track id given to a highway-env vehicle, None if not adopted yet."""
        return self._ids.get(vehicle)

    # ---------------------------------------------------------------- vehicles
    def adopt_vehicles(self, vehicles: list[Any], ego: Any, on_new: Any = None) -> None:
        """Give every vehicle not seen before a track id, a category and a size.

        ``on_new(vehicle)`` runs once per new vehicle (speed scaling).
        """
        if ego not in self._ids:
            self._ids[ego] = EGO_TRACK_ID
            size = np.asarray(self.config["vehicle_types"]["Car"]["lwh"], dtype=np.float64)
            self._sizes[EGO_TRACK_ID] = ("Car", size, "car")
            set_vehicle_size(ego, size[0], size[1])
        for vehicle in vehicles:
            if vehicle in self._ids:
                continue
            self._ids[vehicle] = self.next_id
            self.next_id += 1
            category, size, shape = draw_vehicle_type(self.rng, self.config["vehicle_types"])
            self._sizes[self._ids[vehicle]] = (category, size, shape)
            set_vehicle_size(vehicle, size[0], size[1])
            if on_new is not None:
                on_new(vehicle)

    def vehicle_box_world(self, vehicle: Any) -> np.ndarray:
        """World box (7,) of a highway-env vehicle (centre at half its height)."""
        _, size, _ = self._sizes[self._ids[vehicle]]
        x, y = hw_to_world_xy(vehicle.position)
        yaw = hw_to_world_yaw(vehicle.heading)
        return np.array([x, y, size[2] / 2, size[0], size[1], size[2], yaw])

    # ---------------------------------------------------------------- roadside
    def decorate(self, road: Any, ego: Any) -> None:
        """Place parked cars, guard rails and scripted agents around the ego's start."""
        cfg = self.config
        centre_hw = np.asarray(ego.position, dtype=np.float64)
        radius = min(3000.0, 150.0 + float(cfg["duration"]) * 45.0 * self.speed_scale)
        lanes_by_index = road.network.lanes_dict()
        self._lane_ids = {id(lane): index for index, lane in lanes_by_index.items()}
        lanes = list(lanes_by_index.values())
        road_poly = roadside.road_polygon(lanes, centre_hw, radius + 50.0)
        taken: list[Any] = []
        if cfg["parked_vehicles"] and cfg["parked_density"] > 0:
            self._place_parked(lanes, road_poly, centre_hw, radius, taken)
        if cfg["guard_rails"]:
            self._place_rails(lanes, road_poly, centre_hw, radius, taken)
        if cfg["buildings"] and cfg["building_density"] > 0:
            self._place_buildings(lanes, road_poly, centre_hw, radius, taken)
        self._place_agents(lanes, road_poly, ego, taken)
        if cfg["roadside_clutter"]:  # after the agents, so their draws do not depend on it
            kerb = roadside.kerb_offset(cfg["parked_gap"])
            self.clutter = roadside.place_clutter(lanes, road_poly, centre_hw, radius,
                                                  self.rng, taken, kerb,
                                                  walls=float(cfg["garden_walls"]))

    def _place_buildings(self, lanes, road_poly, centre_hw, radius, taken) -> None:
        """Box buildings facing the road: frontage drawn in [``building_frontage_min``,
        ``building_frontage_max``], depth 8-14 m, height 4-14 m, the facade
        ``building_setback`` metres from the edge; dropped where they would come within 2 m
        of any road (junctions) or overlap a parked car or another building."""
        cfg = self.config
        setback = float(cfg["building_setback"])
        slots = roadside.edge_slots(lanes, setback + 7.0, BUILDING_SLOT, centre_hw, radius)
        n = len(slots.headings)
        frontage = self.rng.uniform(float(cfg["building_frontage_min"]),
                                    float(cfg["building_frontage_max"]), n)
        depth = self.rng.uniform(8.0, 14.0, n)
        height = self.rng.uniform(4.0, 14.0, n)
        occupied = self.rng.uniform(size=n) < float(cfg["building_density"])
        # shift each centre outwards so the facade stays at the setback whatever the depth
        centres = slots.centres + slots.outward * (depth - 14.0)[:, None] / 2
        polys = roadside.footprints(centres, slots.headings, frontage, depth)
        keep = occupied & roadside.free_of_road(roadside.fill_holes(road_poly), polys, 2.0)
        keep = roadside.non_overlapping(polys, keep, taken)
        xy = hw_to_world_xy(centres[keep])
        yaw = np.reshape(hw_to_world_yaw(slots.headings[keep]), -1)
        self.buildings_world = [
            np.array([x, y, h / 2, f, d, h, a])
            for (x, y), f, d, h, a in zip(xy, frontage[keep], depth[keep], height[keep], yaw,
                                          strict=True)
        ]
        taken.extend(polys[keep])

    def _place_parked(self, lanes, road_poly, centre_hw, radius, taken) -> None:
        cfg = self.config
        types = {k: v for k, v in cfg["vehicle_types"].items() if k in ("Car", "Van")}
        types = types or cfg["vehicle_types"]
        width = max(float(t["lwh"][1]) for t in types.values()) * 1.25
        slots = roadside.edge_slots(lanes, float(cfg["parked_gap"]) + width / 2,
                                    roadside.SLOT_LENGTH, centre_hw, radius, self.rng)
        occupied = self.rng.uniform(size=len(slots.headings)) < float(cfg["parked_density"])
        drawn = [draw_vehicle_type(self.rng, types) for _ in range(len(slots.headings))]
        flip = self.rng.uniform(size=len(slots.headings)) < 0.2  # some parked facing the other way
        lengths = np.array([d[1][0] for d in drawn]).reshape(-1)
        widths = np.array([d[1][1] for d in drawn]).reshape(-1)
        headings = slots.headings + np.where(flip, np.pi, 0.0)
        polys = roadside.footprints(slots.centres, headings, lengths, widths)
        keep = occupied & roadside.free_of_road(roadside.fill_holes(road_poly), polys, 0.3)
        keep = roadside.non_overlapping(polys, keep, taken)
        for i in np.flatnonzero(keep):
            category, size, shape = drawn[i]
            x, y = hw_to_world_xy(slots.centres[i])
            box = np.array([x, y, size[2] / 2, size[0], size[1], size[2],
                            hw_to_world_yaw(headings[i])])
            self.parked.append(StaticObject(self.next_id, category, box, shape))
            self.next_id += 1
            taken.append(polys[i])

    def _place_rails(self, lanes, road_poly, centre_hw, radius, taken) -> None:
        """Guard rails: runs of off-road edge samples, simplified into polylines (straight
        stretches become a few long boxes, curves keep 4 m pieces)."""
        cfg = self.config
        slots = roadside.edge_slots(lanes, float(cfg["guard_rail_offset"]) + roadside.RAIL_WIDTH,
                                    roadside.RAIL_SEGMENT, centre_hw, radius)
        n = len(slots.headings)
        polys = roadside.footprints(slots.centres, slots.headings,
                                    np.full(n, roadside.RAIL_SEGMENT),
                                    np.full(n, roadside.RAIL_WIDTH))
        keep = roadside.free_of_road(road_poly, polys, 1.0)
        keep &= ~_overlaps_any(polys, taken)
        self.rail_polylines_world = []
        for run in roadside.runs(keep, slots.group):
            line = shapely.simplify(shapely.LineString(slots.centres[run]), 0.02)
            self.rail_polylines_world.append(hw_to_world_xy(np.asarray(line.coords)))

    def _place_agents(self, lanes, road_poly, ego, taken) -> None:
        cfg = self.config
        centre_hw = np.asarray(ego.position, dtype=np.float64)
        reach = float(cfg["vru_range"])
        wanted = [("Pedestrian", False)] * int(cfg["pedestrians"])
        wanted += [("Cyclist", False)] * int(cfg["cyclists"])
        wanted += [("Pedestrian", True)] * int(cfg["crossing_pedestrians"])
        if not wanted:
            return
        offset = float(cfg["parked_gap"]) + 3.0  # a path outside the parking strip [m]
        route = set(getattr(ego, "route", None) or []) | {ego.lane_index}
        for category, across in wanted:
            spec = VRU_TYPES[category]
            size = draw_size(self.rng, spec)
            agent = self._find_path(lanes, road_poly, centre_hw, reach, offset, category,
                                    size, across, route, taken)
            if agent is not None:
                agent.speed = draw_agent_speed(self.rng, spec)
                self.agents.append(agent)

    def _find_path(self, lanes, road_poly, centre_hw, reach, offset, category, size, across,
                   route, taken) -> ScriptedAgent | None:
        spec = VRU_TYPES[category]
        candidates = [i for i, lane in enumerate(lanes) if float(lane.length) > 10.0]
        for _ in range(40):  # rejection sampling of a start point
            lane = lanes[candidates[int(self.rng.integers(len(candidates)))]]
            if across and self._lane_index(lane) in route:
                continue
            s0, s1 = roadside.lane_s_range(lane, centre_hw, reach)
            if s1 - s0 < 5.0:
                continue
            s = float(self.rng.uniform(s0, s1))
            half = lane.width_at(s) / 2
            if across:
                side = -1.0 if self.rng.uniform() < 0.5 else 1.0
                r0 = side * (half + 3.0 + float(self.rng.uniform(0, 6)))
                direction = -side
            else:
                side = -1.0 if self.rng.uniform() < 0.5 else 1.0
                r0 = side * (half + offset + float(self.rng.uniform(-0.3, 0.3)))
                forward = category == "Cyclist" or self.rng.uniform() < 0.5
                direction = 1.0 if forward else -1.0
            centre = roadside.lane_points(lane, np.array([s]), r0)
            if np.linalg.norm(centre[0] - centre_hw) > reach:
                continue
            heading = roadside.lane_headings(lane, np.array([s]))
            poly = roadside.footprints(centre, heading, size[:1] + 1.0, size[1:2] + 0.5)
            if not across and not roadside.free_of_road(road_poly, poly, 0.2)[0]:
                continue
            if _overlaps_any(poly, taken)[0]:
                continue
            agent = ScriptedAgent(self.next_id, category, size, spec["shape"], lane, s, r0,
                                  0.0, direction, across)
            self.next_id += 1
            return agent
        return None

    def _lane_index(self, lane: Any) -> Any:
        return self._lane_ids.get(id(lane))

    # ---------------------------------------------------------------- objects
    def objects(self, vehicles: list[Any], ego: Any) -> ObjectTable:
        """Labelled objects now (moving vehicles, parked cars, agents), ego excluded."""
        ids, cats, boxes, vels, shapes = [], [], [], [], []
        for vehicle in vehicles:
            if vehicle is ego:
                continue
            track_id = self._ids[vehicle]
            category, _, shape = self._sizes[track_id]
            ids.append(track_id)
            cats.append(category)
            boxes.append(self.vehicle_box_world(vehicle))
            vx, vy = hw_to_world_xy(vehicle.velocity)
            vels.append((vx, vy, 0.0))
            shapes.append(shape)
        for parked in self.parked:
            ids.append(parked.track_id)
            cats.append(parked.category)
            boxes.append(parked.box_world)
            vels.append((0.0, 0.0, 0.0))
            shapes.append(parked.shape)
        for agent in self.agents:
            centre_hw, heading_hw = agent.pose_hw()
            x, y = hw_to_world_xy(centre_hw)
            l, w, h = agent.size_lwh
            ids.append(agent.track_id)
            cats.append(agent.category)
            boxes.append((x, y, h / 2, l, w, h, hw_to_world_yaw(heading_hw)))
            vx, vy = hw_to_world_xy(agent.velocity_hw())
            vels.append((vx, vy, 0.0))
            shapes.append(agent.shape)
        return ObjectTable(
            track_ids=np.asarray(ids, dtype=np.int64),
            categories=cats,
            boxes_world=np.asarray(boxes, dtype=np.float64).reshape(-1, 7),
            velocities_world=np.asarray(vels, dtype=np.float64).reshape(-1, 3),
            shapes=shapes,
        )

    def ego_box_world(self, ego: Any) -> np.ndarray:
        """World box (7,) of the ego."""
        return self.vehicle_box_world(ego)


def _overlaps_any(polys: np.ndarray, taken: list[Any]) -> np.ndarray:
    if not taken or len(polys) == 0:
        return np.zeros(len(polys), dtype=bool)
    tree = shapely.STRtree(np.array(taken, dtype=object))
    hits = tree.query(polys, predicate="intersects")
    mask = np.zeros(len(polys), dtype=bool)
    mask[np.unique(hits[0])] = True
    return mask
