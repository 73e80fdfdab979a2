"""The city's pedestrians: walkers, standers and groups on the pavements, crossers at the
junctions (:class:`CityWalker`), placed by seeded rejection sampling around the junction the
ego drives to (where it waits at red, as KITTI's ego waits among its pedestrians); and the
cyclist on the main street's cycle lane (a strip at the carriageway's edge, between the
traffic and the parked cars, as painted on many German town streets), whom the ego passes
or meets, or who comes towards the ego at a red and waits at the far stop line. Cars
keep to their lane's centre, so they pass it without touching; nothing reacts to it.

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
from envs.signals import CROSS, GREEN, MAIN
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
CROSSWALK_LANES = (0.0, 0.8, -0.8)  # [m] off the crosswalk's centre line (a 4 m crosswalk):
# a retry moves the crosser to the next, so people pass each other and wait side by side
WALK_ON_SHIFT = 0.3  # [m] a crosser ends 1.3 m beyond the far kerb, in the walking band
CYCLE_LANE = 0.1  # [m] a cyclist's centre beyond its lane's edge: on the strip between the
# traffic (a truck's side within 1.45 m of the lane's centre) and the parked cars (parked_gap)


@dataclass
class CityWalker(ScriptedAgent):
    """A scripted pedestrian or cyclist that may wait ``wait`` seconds before it moves and
    stops after ``distance`` metres (a crossing ends on the far pavement, a cyclist at the
    kerb of a red; None: it goes on). A crosser with ``then`` +1 / -1 walks on along the far
    pavement in that direction of the lane once across (0: it stands there)."""

    wait: float = 0.0
    distance: float | None = None
    then: float = 0.0

    def lane_coordinates(self, t: float) -> tuple[float, float]:
        moved = self.speed * max(0.0, t - self.wait)
        travelled = moved if self.distance is None else min(moved, self.distance)
        travelled *= self.direction
        if self.across:
            s = self.s0 + self.then * (moved - travelled * self.direction)
            return s, self.r0 + travelled
        return self.s0 + travelled, self.r0

    def walking_on(self, t: float) -> bool:
        """A crosser across the street and walking on along the pavement at ``t``."""
        return bool(self.across and self.then and self.distance is not None
                    and self.speed * (t - self.wait) > self.distance)

    def pose_hw(self, t: float | None = None) -> tuple[np.ndarray, float]:
        t = self.t if t is None else t
        centre, heading = super().pose_hw(t)
        if self.walking_on(t):  # along the lane now, not across it
            s, _ = self.lane_coordinates(t)
            heading = float(roadside.lane_headings(self.lane, np.array([s]))[0]) \
                + (np.pi if self.then < 0 else 0.0)
        return centre, heading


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
    red = getattr(road, "ego_red", True)
    scale = 1.0 if red else city["green_pedestrian_scale"]
    agents: list[Any] = []
    if rng.uniform() < city["path_cyclist_share"]:  # first: the longest path to fit
        agents += _path_cyclist(world, placer, rng, road, ego_x, ahead[:1], red, kerb, city,
                                lane_width)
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
    """A pedestrian at one of the junction's four crosswalks whose green is on or comes
    within the episode (those whose crossing lies beyond it are not there yet): it crosses
    at a seeded moment of the green (hurrying where little is left) or 1 s into the next,
    reaches the far kerb before the green ends and walks on along the far pavement, away
    from the junction."""
    w, crosswalk = street
    j = road.junctions.index(junction)
    near, far = w / 2 + kerb + CROSSWALK_EXTRA, -(w / 2 + w + kerb + CROSSWALK_EXTRA)
    distance = near - far + WALK_ON_SHIFT  # to the walking band of the far pavement
    fastest = distance / city["walk_speed_max"]  # [s] the quickest crossing
    duration = float(world.config["duration"])
    plan = junction.plan
    groups = (CROSS, CROSS, MAIN, MAIN)  # the green each arm's crossers walk in
    soon = [a for a in range(4)  # the people who cross within the episode are the ones there
            if plan.green_left(groups[a], 0.0) - 1.0 > fastest
            or plan.wait_for_green(groups[a], 0.0) + 1.0 < duration - fastest]
    for k in range(TRIES):
        arm = int(rng.choice(soon)) if soon else int(rng.integers(4))
        side = crosswalk + CROSSWALK_LANES[k % len(CROSSWALK_LANES)]  # [m] from the box
        if arm < 2:  # across the main street, west (0) or east (1) of the box: cross green
            lane = road.network.get_lane(("w", "e", 0))
            s = junction.x + (-1 if arm == 0 else 1) * (w + side)
        else:  # across the cross street, north (2) or south (3) of the box: main green
            lane = road.network.get_lane((f"n{j}", f"s{j}", 0))
            s = float(lane.length) / 2 + (-1 if arm == 2 else 1) * (w + side)
        group = groups[arm]
        start_near = rng.uniform() < 0.5
        r0, direction = (near, -1.0) if start_near else (far, 1.0)
        box = junction.x if arm < 2 else float(lane.length) / 2  # the junction, along lane
        then = 1.0 if s > box else -1.0  # then on along the pavement, away from it
        speed = float(rng.uniform(city["walk_speed_min"], city["walk_speed_max"]))
        left = plan.green_left(group, 0.0) - 1.0  # [s] of green now, less a margin
        if left > distance / speed:  # it is green: cross at a seeded time within it
            wait = float(rng.uniform(0.0, left - distance / speed))
        elif left > fastest:  # little green left: start now, hurrying to finish within it
            speed, wait = distance / left, 0.0
        else:  # cross 1 s into the next green, fast enough to finish within it
            green = plan.green_length(group)
            speed = max(speed, distance / max(green - 2.0, 1.0))
            wait = plan.wait_for_green(group, 0.0) + 1.0
        agent = _new_agent(world, lane, s, r0, speed, direction, rng, across=True,
                           wait=wait, distance=distance, then=then)
        if _keep(world, placer, [agent], on_road_ok=True):
            return [agent]
    return []


def _path_cyclist(world, placer, rng, road, ego_x, junction, red, kerb, city,
                  lane_width) -> list[Any]:
    """A cyclist on the cycle lane of the main street (see module doc). Where the ego's
    light is green it starts ``path_cyclist_ahead`` metres ahead of the ego, riding with it
    or, with the odds ``path_cyclist_oncoming_share``, towards it; where it is red it starts
    as far beyond the junction's stop line on the far side, comes towards the ego and stops
    at that line (the same red). A candidate that would be over a cross street while the
    main street's light there is not green is redrawn."""
    spec = VRU_TYPES["Cyclist"]
    oncoming = red or rng.uniform() < city["path_cyclist_oncoming_share"]
    index = ("E", "W", 0) if oncoming else ("w", "e", 0)
    lane = road.network.get_lane(index)
    r = lane.width_at(0.0) / 2 + CYCLE_LANE
    lines = [line for line in getattr(road, "stop_lines", ())
             if line.lane_index == index and junction and line.plan is junction[0].plan]
    times = np.arange(0.0, float(world.config["duration"]) + 1e-9, 0.1)
    # at red it rides up to the far stop line: its start is measured from there, not the ego
    origin = lane.position(lines[0].s_stop, 0.0)[0] if lines and red else ego_x
    for _ in range(TRIES):
        x = origin + float(rng.uniform(city["path_cyclist_ahead_min"],
                                       city["path_cyclist_ahead_max"]))
        s = float(lane.local_coordinates(np.array([x, 0.0]))[0])
        speed = float(rng.uniform(city["cyclist_speed_min"], city["cyclist_speed_max"]))
        size = draw_size(rng, spec)
        distance = None
        if lines and red:  # the junction's far stop line, its front wheel on it
            s_stop = lines[0].s_stop - size[0] / 2
            if s <= s_stop < s + speed * times[-1]:
                distance = s_stop - s
        agent = CityWalker(0, "Cyclist", size, spec["shape"], lane, s, r, speed, 1.0,
                           distance=distance)
        if _over_red_box(agent, road, times, lane_width) \
                or not _keep(world, placer, [agent], on_road_ok=True):
            continue
        return [agent]
    return []


def _over_red_box(agent: CityWalker, road: Any, times: np.ndarray, lane_width: float) -> bool:
    """The cyclist's box reaches over a cross street at some instant when the main street's
    light there is not green (cross traffic may be in the junction then)."""
    x = np.array([agent.pose_hw(t)[0][0] for t in times])
    reach = lane_width + agent.size_lwh[0] / 2 + MARGIN
    return any(junction.plan.state(MAIN, float(t)) != GREEN
               for junction in getattr(road, "junctions", ())
               for t in times[np.abs(x - junction.x) < reach])
