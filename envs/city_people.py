"""The city's pedestrians: walkers, standers and groups on the pavements, crossers at the
junctions (:class:`CityWalker`), placed by seeded rejection sampling around the junction the
ego drives to (where it waits at red, as KITTI's ego waits among its pedestrians).

A candidate is kept when its footprint, sampled every half second over the episode, stays
off the road (pavement pedestrians), off the parked cars, buildings and street furniture,
and off every pedestrian placed before it at the same instants. Crossers wait at the kerb
for their crosswalk's green (the green of the traffic they do not cross) and walk across
in time to finish within it: at a seeded instant of the green on at the start, or 1 s into
the next one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from envs import roadside
from envs.agents import ScriptedAgent
from envs.config import VRU_TYPES
from envs.signals import CROSS, MAIN
from envs.traffic import draw_size
from envs.world import TrafficWorld

WALK_BAND = (1.15, 1.5)  # [m] lateral band beyond the kerb where walkers pass between the
# furniture at the pavement's front edge (signs to 0.75) and the trees' trunks (from 1.9)
STAND_BAND = (0.9, 2.9)  # [m] where pedestrians may stand (between the items)
MARGIN = 0.1  # [m] clearance around a pedestrian's footprint
TIME_STEP = 0.5  # [s] instants at which paths are checked
TRIES = 30  # [] rejection-sampling attempts per pedestrian
CROSS_PAVEMENT = 50.0  # [m] cross streets' pavements are peopled this far from the junction
CROSSWALK_EXTRA = 1.0  # [m] a crosser waits this far beyond the kerb


@dataclass
class CityWalker(ScriptedAgent):
    """A scripted pedestrian that may wait ``wait`` seconds before it walks and stops after
    ``distance`` metres (a crossing ends at the far kerb; None: it walks on)."""

    wait: float = 0.0
    distance: float | None = None

    def lane_coordinates(self, t: float) -> tuple[float, float]:
        travelled = self.speed * max(0.0, t - self.wait)
        if self.distance is not None:
            travelled = min(travelled, self.distance)
        travelled *= self.direction
        if self.across:
            return self.s0, self.r0 + travelled
        return self.s0 + travelled, self.r0


def _obstacles(world: TrafficWorld) -> list[Any]:
    """Footprints (plane coordinates) of the parked cars, buildings and low furniture."""
    boxes = [p.box_world for p in world.parked] + list(world.buildings_world)
    if world.clutter is not None:
        boxes += [item.box_world for item in world.clutter.items
                  if item.box_world[2] - item.box_world[5] / 2 < 1.0]  # not the tree crowns
    if not boxes:
        return []
    b = np.asarray(boxes, dtype=np.float64)
    centres = np.column_stack([b[:, 0], -b[:, 1]])  # world -> plane (envs.traffic)
    return list(roadside.footprints(centres, -b[:, 6], b[:, 3], b[:, 4]))


class _Placer:
    """Keeps the footprints of what is placed, per instant, and tests candidates."""

    def __init__(self, world: TrafficWorld, road_poly: Any, duration: float):
        self.world = world
        self.times = np.arange(0.0, duration + 1e-9, TIME_STEP)
        self.road = shapely.buffer(road_poly, MARGIN)
        shapely.prepare(self.road)
        static = _obstacles(world)
        self.static = shapely.STRtree(static) if static else None
        self.moving: list[list[Any]] = [[] for _ in self.times]

    def footprints(self, agent: Any) -> np.ndarray:
        poses = [agent.pose_hw(t) for t in self.times]
        centres = np.array([p[0] for p in poses])
        headings = np.array([p[1] for p in poses])
        n = len(self.times)
        return roadside.footprints(centres, headings, np.full(n, agent.size_lwh[0] + MARGIN),
                                   np.full(n, agent.size_lwh[1] + MARGIN))

    def fits(self, polys: np.ndarray, on_road_ok: bool) -> bool:
        if not on_road_ok and shapely.intersects(self.road, polys).any():
            return False
        if self.static is not None and len(self.static.query(polys, predicate="intersects")[0]):
            return False
        return not any(others and shapely.intersects(p, np.array(others, dtype=object)).any()
                       for p, others in zip(polys, self.moving, strict=True))

    def add(self, polys: np.ndarray) -> None:
        for others, p in zip(self.moving, polys, strict=True):
            others.append(p)


def place_pedestrians(world: TrafficWorld, road: Any, ego: Any, city: dict[str, float],
                      lane_width: float, crosswalk: float) -> list[Any]:
    """All pedestrians of an episode (see module doc), track ids from ``world.next_id``.

    Args:
        city: the checked city keys (``envs.city.validate_city``).
        lane_width: [m] of the street's lanes; crosswalk: [m] from a junction box's edge
            to its crosswalks' centre lines.
    """
    cfg = world.config
    rng = world.rng
    lanes = road.network.lanes_list()
    ego_x = float(ego.position[0])
    ahead = [j for j in getattr(road, "junctions", ()) if j.x > ego_x]
    reach = city["pedestrian_reach"]
    focus = ahead[0].x if ahead else ego_x + reach  # the ego drives +x and stops there at red
    centre = np.array([focus, 0.0])
    road_poly = roadside.road_polygon(lanes, centre, reach + 60.0)
    placer = _Placer(world, road_poly, float(cfg["duration"]))
    kerb = roadside.kerb_offset(cfg["parked_gap"])
    scale = 1.0 if getattr(road, "ego_red", True) else city["green_pedestrian_scale"]
    agents: list[Any] = []
    for lane in lanes:
        s0, s1 = roadside.lane_s_range(lane, centre, reach)
        if abs(float(lane.direction[1])) > 0.5:  # a cross street: near the main street only
            if abs(float(lane.start[0]) - focus) > reach:
                continue
            mid = float(lane.length) / 2
            s0, s1 = max(s0, mid - CROSS_PAVEMENT), min(s1, mid + CROSS_PAVEMENT)
        length = max(0.0, s1 - s0)
        for kind, key in (("walk", "walkers_per_100m"), ("stand", "standers_per_100m"),
                          ("group", "groups_per_100m")):
            for _ in range(int(rng.poisson(scale * city[key] * length / 100.0))):
                agents += _pavement(world, placer, rng, lane, (s0, s1), kerb, kind, city)
    for junction in ahead[:1]:  # crossers at the junction the ego drives to
        mean = scale * city["crossers_per_junction"]  # its integer part, one more at the
        count = int(mean) + int(rng.uniform() < mean % 1.0)  # fraction's odds: a crossing
        for _ in range(count):  # with people at every red, not a Poisson lottery
            agents += _crosser(world, placer, rng, road, junction, kerb, city,
                               (lane_width, crosswalk))
    return agents


def _new_agent(world: TrafficWorld, lane: Any, s: float, r: float, speed: float,
               direction: float, rng: np.random.Generator, **kwargs: Any) -> CityWalker:
    spec = VRU_TYPES["Pedestrian"]
    return CityWalker(0, "Pedestrian", draw_size(rng, spec), spec["shape"], lane, s, r,
                      speed, direction, **kwargs)


def _keep(world: TrafficWorld, placer: _Placer, group: list[Any], on_road_ok: bool) -> bool:
    polys = [placer.footprints(a) for a in group]
    for k, p in enumerate(polys):  # members of a group must not overlap each other
        if not placer.fits(p, on_road_ok) or any(
                shapely.intersects(p, q).any() for q in polys[:k]):
            return False
    for agent, p in zip(group, polys, strict=True):
        placer.add(p)
        agent.track_id = world.next_id
        world.next_id += 1
    return True


def _pavement(world, placer, rng, lane, s_range, kerb, kind, city) -> list[Any]:
    """A walker, a stander or a group of 2-4 on the pavement right of ``lane``."""
    half = lane.width_at(s_range[0]) / 2
    members = 1 if kind != "group" else int(rng.integers(2, 5))
    for _ in range(TRIES):
        s = float(rng.uniform(*s_range))
        walking = kind == "walk" or (kind == "group" and rng.uniform() < 0.5)
        r = half + kerb + float(rng.uniform(*(WALK_BAND if walking else STAND_BAND)))
        direction = 1.0 if rng.uniform() < 0.5 else -1.0
        speed = float(rng.uniform(city["walk_speed_min"], city["walk_speed_max"])) \
            if walking else 0.0
        group = [_new_agent(world, lane, s - direction * 1.1 * k,
                            r + (0.7 if k % 2 and not walking else 0.0)
                            * (1 if r < half + kerb + 1.8 else -1),
                            speed, direction, rng) for k in range(members)]
        if _keep(world, placer, group, on_road_ok=False):
            return group
    return []


def _crosser(world, placer, rng, road, junction, kerb, city, street) -> list[Any]:
    """A pedestrian waiting at one of the junction's four crosswalks, who crosses at the
    start of its green and reaches the far kerb before the green ends."""
    w, crosswalk = street
    j = road.junctions.index(junction)
    for _ in range(TRIES):
        arm = int(rng.integers(4))
        if arm < 2:  # across the main street, west (0) or east (1) of the box: cross green
            lane = road.network.get_lane(("w", "e", 0))
            s = junction.x + (-1 if arm == 0 else 1) * (w + crosswalk)
            group = CROSS
        else:  # across the cross street, north (2) or south (3) of the box: main green
            lane = road.network.get_lane((f"n{j}", f"s{j}", 0))
            s = float(lane.length) / 2 + (-1 if arm == 2 else 1) * (w + crosswalk)
            group = MAIN
        near, far = w / 2 + kerb + CROSSWALK_EXTRA, -(w / 2 + w + kerb + CROSSWALK_EXTRA)
        start_near = rng.uniform() < 0.5
        r0, direction = (near, -1.0) if start_near else (far, 1.0)
        distance = near - far
        speed = float(rng.uniform(city["walk_speed_min"], city["walk_speed_max"]))
        left = junction.plan.green_left(group, 0.0) - 1.0  # [s] of green now, less a margin
        if left > distance / speed:  # it is green: cross at a seeded time within it
            wait = float(rng.uniform(0.0, left - distance / speed))
        else:  # cross 1 s into the next green, fast enough to finish within it
            green = junction.plan.green_length(group)
            speed = max(speed, distance / max(green - 2.0, 1.0))
            wait = junction.plan.wait_for_green(group, 0.0) + 1.0
        agent = _new_agent(world, lane, s, r0, speed, direction, rng, across=True,
                           wait=wait, distance=distance)
        if _keep(world, placer, [agent], on_road_ok=True):
            return [agent]
    return []
