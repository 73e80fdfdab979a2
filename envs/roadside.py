"""Roadside content that highway-env lacks: parked cars, guard rails, pedestrians, cyclists,
and the clutter of urban streets (raised sidewalks, poles, signs, trees, hedges).

Everything here is placed in highway-env's plane coordinates (left-handed,
see :mod:`envs.traffic`) next to the road network, and converted to the world
frame only when actors are built. The road surface is the union of all lane
strips (shapely), so placement works on straight, sine and circular lanes
alike: a candidate is kept when its footprint stays off every lane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from highway_env.road.lane import CircularLane, SineLane, StraightLane

from envs.traffic import hw_to_world_xy, hw_to_world_yaw

SAMPLE_STEP = 2.0  # [m] spacing of lane samples for the road polygon
SLOT_LENGTH = 7.0  # [m] one parking slot along the edge
RAIL_SEGMENT = 4.0  # [m] length of one guard-rail box
RAIL_WIDTH = 0.3  # [m]
# Urban clutter (place_clutter): a raised sidewalk outside the parking strip, street
# furniture at its front edge, trees on it, hedges behind it.
SIDEWALK_WIDTH = 3.0  # [m]
CURB_HEIGHT = 0.18  # [m] sidewalk top above the road (the real sample's kerb: ~0.17)
SIDEWALK_STEP = 4.0  # [m] edge samples of the sidewalk polylines
TREE_STEP = 12.0  # [m] tree slots along a sidewalk
TREE_PROB = 0.9  # [] share of tree slots holding a tree
POLE_STEP = 30.0  # [m] street-light slots
SIGN_STEP = 40.0  # [m] sign slots
HEDGE_STEP = 6.0  # [m] hedge slots behind the sidewalk
HEDGE_PROB = 0.7
WALL_STEP = 5.0  # [m] garden-wall slots along the sidewalk's back edge
WALL_LENGTH = (4.4, 4.8)  # [m] one wall or fence panel (gaps between panels: gates, drives)
WALL_HEIGHT = (1.2, 2.2)  # [m] the low walls and fences of front gardens
BORDER_PROBE = 0.25  # [m] beyond a lane's border: a point there on another lane makes it inner
PARKING_STRIP = 2.6  # [m] from the parked cars' road-side edge to the kerb
VERGE_RAMP = 2.0  # [m] width of the bank from the sidewalk's back edge to the verge


def kerb_offset(parked_gap: float) -> float:
    """Distance [m] from the road edge to the kerb of the raised sidewalk: beyond the
    parking strip."""
    return float(parked_gap) + PARKING_STRIP


def road_crown(lanes: list[Any]) -> tuple[float, float] | None:
    """World y of the crown line and the half width [m] of a straight two-way road along x
    (every lane straight and parallel to highway-env's x axis, lanes in both directions),
    for a cambered terrain; None for any other road (one-way, curved, junctions)."""
    if not lanes or not all(type(lane) is StraightLane and abs(lane.direction[1]) < 1e-9
                            for lane in lanes):
        return None
    if len({float(np.sign(lane.direction[0])) for lane in lanes}) < 2:
        return None
    lo = min(float(lane.start[1]) - lane.width / 2 for lane in lanes)
    hi = max(float(lane.start[1]) + lane.width / 2 for lane in lanes)
    return -(lo + hi) / 2, (hi - lo) / 2  # world y flips (envs.traffic.hw_to_world_xy)


def road_segments(lanes: list[Any], centre_hw: np.ndarray, radius: float,
                  step: float = SAMPLE_STEP) -> tuple[tuple[float, ...], ...]:
    """Lane strips near ``centre_hw`` as world segments ``(x0, y0, x1, y1, half_width)`` (a
    straight lane one segment, a curved one every ``step`` metres): the road of a
    :class:`lidar_sim.Terrain` verge."""
    out: list[tuple[float, ...]] = []
    for lane in lanes:
        s0, s1 = lane_s_range(lane, centre_hw, radius)
        if s1 - s0 < 0.5:
            continue
        straight = type(lane) is StraightLane
        s = np.array([s0, s1]) if straight else np.linspace(
            s0, s1, max(2, int(np.ceil((s1 - s0) / step)) + 1))
        xy = hw_to_world_xy(lane_points(lane, s, 0.0)).reshape(-1, 2)
        half = float(lane.width_at(s0)) / 2
        out += [(float(a[0]), float(a[1]), float(b[0]), float(b[1]), half)
                for a, b in zip(xy[:-1], xy[1:], strict=True)]
    return tuple(out)


def lane_points(lane: Any, s: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """Plane positions ``(N, 2)`` of lane coordinates (s, r), vectorised where possible."""
    s = np.asarray(s, dtype=np.float64)
    r = np.broadcast_to(np.asarray(r, dtype=np.float64), s.shape)
    if isinstance(lane, SineLane):
        r = r + lane.amplitude * np.sin(lane.pulsation * s + lane.phase)
    if isinstance(lane, StraightLane):
        return lane.start + s[:, None] * lane.direction + r[:, None] * lane.direction_lateral
    if isinstance(lane, CircularLane):
        phi = lane.direction * s / lane.radius + lane.start_phase
        rad = lane.radius - r * lane.direction
        return lane.center + rad[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.array([lane.position(a, b) for a, b in zip(s, r, strict=True)]).reshape(-1, 2)


def lane_headings(lane: Any, s: np.ndarray) -> np.ndarray:
    """Lane headings (highway-env convention) at ``s``, ``(N,)``."""
    s = np.asarray(s, dtype=np.float64)
    if isinstance(lane, SineLane):
        slope = lane.amplitude * lane.pulsation * np.cos(lane.pulsation * s + lane.phase)
        return lane.heading + np.arctan(slope)
    if isinstance(lane, StraightLane):
        return np.full(s.shape, lane.heading)
    if isinstance(lane, CircularLane):
        return lane.direction * s / lane.radius + lane.start_phase + np.pi / 2 * lane.direction
    return np.array([lane.heading_at(a) for a in s])


def lane_s_range(lane: Any, centre_hw: np.ndarray, radius: float) -> tuple[float, float]:
    """The part of a lane worth decorating: within ``radius`` of ``centre_hw`` for long straight
    lanes (highway lanes are 10 km), the whole lane otherwise."""
    length = float(lane.length)
    if isinstance(lane, StraightLane) and not isinstance(lane, SineLane):
        s_proj = float(np.dot(centre_hw - lane.start, lane.direction))
        return max(0.0, s_proj - radius), min(length, s_proj + radius)
    return 0.0, length


def road_polygon(lanes: list[Any], centre_hw: np.ndarray, radius: float) -> Any:
    """Union of the lane strips near ``centre_hw`` (a shapely geometry, plane coordinates)."""
    strips = []
    for lane in lanes:
        s0, s1 = lane_s_range(lane, centre_hw, radius)
        if s1 - s0 < 0.5:
            continue
        s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / SAMPLE_STEP)) + 1))
        half = np.array([lane.width_at(a) for a in s[:1]])[0] / 2
        left = lane_points(lane, s, -half)
        right = lane_points(lane, s, half)
        ring = np.concatenate([left, right[::-1]])
        strips.append(shapely.make_valid(shapely.Polygon(ring)))
    if not strips:
        return shapely.Polygon()
    return shapely.union_all(strips)


def fill_holes(geometry: Any) -> Any:
    """The road polygon with its holes filled (a roundabout's island, a merge's gore).

    A 1 m morphological closing first seals the slivers between adjacent lane
    strips, which would otherwise connect an island to the outside.
    """
    closed = shapely.buffer(shapely.buffer(geometry, 1.0), -1.0)
    parts = getattr(closed, "geoms", [closed])
    return shapely.union_all([shapely.Polygon(p.exterior) for p in parts if not p.is_empty])


def footprints(centres: np.ndarray, headings: np.ndarray, length: np.ndarray,
               width: np.ndarray) -> np.ndarray:
    """Rotated rectangles as an array of shapely polygons."""
    c, s = np.cos(headings), np.sin(headings)
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * 0.5
    local = signs[None] * np.stack([length, width], axis=1)[:, None, :]
    x = centres[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    y = centres[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    return shapely.polygons(np.stack([x, y], axis=-1))


@dataclass
class EdgeSlots:
    """Candidate places along road edges: plane centres ``(N, 2)``, headings ``(N,)``,
    ``group (N,)`` (one group per (lane, side), in order along the lane) and ``outward (N, 2)``
    unit vectors pointing away from the slot's lane."""

    centres: np.ndarray
    headings: np.ndarray
    group: np.ndarray
    outward: np.ndarray


def edge_slots(lanes: list[Any], offset: float, step: float, centre_hw: np.ndarray,
               radius: float, rng: np.random.Generator | None = None) -> EdgeSlots:
    """Positions ``offset`` metres outside each lane's two borders, every ``step`` metres.

    Only the road's outer borders count: where another lane lies just beyond a border (a
    lane beside it, the other direction's lane across the centre line), that border has
    no slots, since ``offset`` from it would measure from the middle of the road. Callers
    still drop every candidate whose footprint touches the road (junctions, curves).
    """
    centres, headings, groups, outward = [], [], [], []
    for lane_number, lane in enumerate(lanes):
        s0, s1 = lane_s_range(lane, centre_hw, radius)
        if s1 - s0 < step:
            continue
        s = np.arange(s0 + step / 2, s1, step)
        if rng is not None:
            s = s + rng.uniform(-0.15, 0.15, s.shape) * step
        half = lane.width_at(s0) / 2
        for side_number, side in enumerate((-1.0, 1.0)):
            outer = ~_on_other_lane(lanes, lane, lane_points(lane, s, side * (half + BORDER_PROBE)))
            here = lane_points(lane, s[outer], side * (half + offset))
            further = lane_points(lane, s[outer], side * (half + offset + 1.0))
            centres.append(here)
            outward.append((further - here) / np.linalg.norm(further - here, axis=1,
                                                             keepdims=True))
            headings.append(lane_headings(lane, s[outer]))
            groups.append(np.full(int(outer.sum()), 2 * lane_number + side_number))
    if not centres:
        return EdgeSlots(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64),
                         np.zeros((0, 2)))
    centres_all, headings_all = np.concatenate(centres), np.concatenate(headings)
    near = np.linalg.norm(centres_all - centre_hw, axis=1) <= radius
    return EdgeSlots(centres_all[near], headings_all[near], np.concatenate(groups)[near],
                     np.concatenate(outward)[near])


def _on_other_lane(lanes: list[Any], lane: Any, points: np.ndarray) -> np.ndarray:
    """Whether each point ``(N, 2)`` lies on a lane of ``lanes`` other than ``lane``."""
    hit = np.zeros(len(points), dtype=bool)
    for other in lanes:
        if other is lane:
            continue
        for k, point in enumerate(points):
            if not hit[k]:
                hit[k] = other.on_lane(point)
    return hit


def runs(mask: np.ndarray, group: np.ndarray) -> list[np.ndarray]:
    """Index arrays of maximal runs of consecutive True entries within one group."""
    out: list[np.ndarray] = []
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return out
    breaks = np.flatnonzero((np.diff(idx) != 1) | (np.diff(group[idx]) != 0)) + 1
    for run in np.split(idx, breaks):
        if len(run) >= 2:
            out.append(run)
    return out


def free_of_road(road: Any, polys: np.ndarray, margin: float) -> np.ndarray:
    """Mask of footprints at least ``margin`` metres away from the road surface."""
    if len(polys) == 0:
        return np.zeros(0, dtype=bool)
    grown = shapely.buffer(road, margin) if margin > 0 else road
    shapely.prepare(grown)
    return ~shapely.intersects(grown, polys)


def non_overlapping(polys: np.ndarray, keep: np.ndarray, taken: list[Any]) -> np.ndarray:
    """Greedy filter: drop candidates overlapping earlier kept ones or ``taken`` polygons."""
    out = keep.copy()
    tree_geoms = list(taken)
    for i in np.flatnonzero(keep):
        poly = polys[i]
        if tree_geoms and shapely.intersects(poly, np.array(tree_geoms, dtype=object)).any():
            out[i] = False
            continue
        tree_geoms.append(poly)
    return out


@dataclass
class ClutterItem:
    """One static roadside object: category, lidar_sim shape, world box ``(7,)``."""

    category: str
    shape: str
    box_world: np.ndarray


@dataclass
class Clutter:
    """Urban roadside clutter, world frame: sidewalk centre polylines (build them with
    ``lidar_sim.barrier_segments(line, height=CURB_HEIGHT, thickness=SIDEWALK_WIDTH,
    category="Sidewalk")``; their points are ground) and static items (labelled
    background)."""

    sidewalk_polylines_world: list[np.ndarray]
    items: list[ClutterItem]


def _item_boxes(slots: EdgeSlots, keep: np.ndarray, lwh: np.ndarray, base_z: np.ndarray,
                category: str, shape: str) -> list[ClutterItem]:
    xy = hw_to_world_xy(slots.centres[keep]).reshape(-1, 2)
    yaw = np.reshape(hw_to_world_yaw(slots.headings[keep]), -1)
    size, z0 = lwh[keep], base_z[keep]
    return [ClutterItem(category, shape, np.array([x, y, b + s[2] / 2, s[0], s[1], s[2], a]))
            for (x, y), s, b, a in zip(xy, size, z0, yaw, strict=True)]


def place_clutter(lanes: list[Any], road: Any, centre_hw: np.ndarray, radius: float,
                  rng: np.random.Generator, taken: list[Any], kerb: float,
                  walls: float = 0.0) -> Clutter:
    """Sidewalks, street lights, signs, trees (trunk + porous crown), hedges and, in a share
    ``walls`` of the slots a hedge leaves free, garden walls along every road edge, ``kerb``
    metres outside it (beyond the parking strip).

    Every candidate is dropped where its footprint comes within 0.1 m of a road or
    overlaps ``taken`` (parked cars, rails, buildings) or an item placed before it; the
    footprints of the items kept are added to ``taken``. All draws come from ``rng``.
    """
    road_all = fill_holes(road)
    # Sidewalks: runs of free edge samples, simplified into polylines (as guard rails).
    walk = edge_slots(lanes, kerb + SIDEWALK_WIDTH / 2, SIDEWALK_STEP, centre_hw, radius)
    n = len(walk.headings)
    polys = footprints(walk.centres, walk.headings, np.full(n, SIDEWALK_STEP),
                       np.full(n, SIDEWALK_WIDTH))
    free = free_of_road(road_all, polys, 0.1)
    lines = []
    for run in runs(free, walk.group):
        line = shapely.simplify(shapely.LineString(walk.centres[run]), 0.02)
        lines.append(hw_to_world_xy(np.asarray(line.coords)))
    on_walk = [p for p, k in zip(polys, free, strict=True) if k]

    items: list[ClutterItem] = []
    kinds = (
        # category, shape, offset from the kerb, step, probability, l, w, h ranges, on walk
        ("Pole", "box", 0.4, POLE_STEP, 1.0, (0.2, 0.2), (0.2, 0.2), (6.0, 8.0), True),
        ("Sign", "sign", 0.3, SIGN_STEP, 0.7, (0.06, 0.08), (0.6, 0.9), (2.3, 3.0), True),
        ("Trunk", "box", SIDEWALK_WIDTH - 0.9, TREE_STEP, TREE_PROB, (0.25, 0.4),
         (0.25, 0.4), (1.8, 3.0), True),
        ("Vegetation", "foliage", SIDEWALK_WIDTH + 0.9, HEDGE_STEP, HEDGE_PROB, (2.0, 5.0),
         (1.0, 1.6), (1.0, 2.5), False),
    )
    if walls > 0:  # before the hedges, and only when asked: without walls, the draws stay
        wall = ("Wall", "box", SIDEWALK_WIDTH + 0.25, WALL_STEP, walls, WALL_LENGTH,
                (0.2, 0.3), WALL_HEIGHT, False)
        kinds = (*kinds[:3], wall, kinds[3])
    for category, shape, offset, step, prob, l_rng, w_rng, h_rng, raised in kinds:
        slots = edge_slots(lanes, kerb + offset, step, centre_hw, radius, rng)
        n = len(slots.headings)
        lwh = np.column_stack([rng.uniform(*l_rng, n), rng.uniform(*w_rng, n),
                               rng.uniform(*h_rng, n)])
        wanted = rng.uniform(size=n) < prob
        polys = footprints(slots.centres, slots.headings, lwh[:, 0], lwh[:, 1])
        # a wall keeps behind the sidewalk of every lane (the slots of a lane's inner border
        # would put it on the other side's parking strip)
        clear = kerb + SIDEWALK_WIDTH + 0.05 if category == "Wall" else 0.1
        keep = wanted & free_of_road(road_all, polys, clear)
        keep = non_overlapping(polys, keep, taken)
        base = np.full(n, CURB_HEIGHT if raised and on_walk else 0.0)
        if raised and on_walk:  # on the sidewalk only where one was laid
            grid = shapely.union_all(on_walk)
            keep &= shapely.within(shapely.points(slots.centres), grid)
        items += _item_boxes(slots, keep, lwh, base, category, shape)
        taken.extend(polys[keep])
        if category == "Trunk":  # a porous crown on each trunk
            crown = np.column_stack([rng.uniform(2.5, 5.0, n), rng.uniform(2.5, 5.0, n),
                                     rng.uniform(2.0, 4.0, n)])
            crown[:, 1] = crown[:, 0] * rng.uniform(0.8, 1.0, n)
            top = base + lwh[:, 2] - 0.3
            items += _item_boxes(slots, keep, crown, top, "Vegetation", "foliage")
    return Clutter(lines, items)
