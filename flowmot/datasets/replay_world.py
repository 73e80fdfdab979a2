"""The static world of a replayed sequence, laid along the ego's path (world frame).

A real sequence's labels say nothing about its streets, so the replay draws one: a
kerb on each side of the path the ego drove (KITTI drives on the right: the right kerb
close, the left one beyond an oncoming lane), raised sidewalks behind the kerbs, street
lights and trees (trunk and porous crown) on them and hedges behind them, with the
sizes, spacings and probabilities of the simulator's urban clutter (``envs.roadside``).
Nothing is placed where a labelled object stands at any frame (its footprint, 0.3 m
wider) or on the road, so the replayed objects keep their real places.
"""

from __future__ import annotations

import numpy as np
import shapely

from envs import roadside
from lidar_sim import Actor, barrier_segments

RIGHT_KERB = 4.0  # [m] from the ego path: half the ego's lane and a parking strip
LEFT_KERB = 7.5  # [m] an oncoming lane more
EXTEND = 80.0  # [m] the path is extended at both ends by one sensor range
KEEP_CLEAR = 0.3  # [m] margin around every labelled object's footprint
# category, shape, offset behind the kerb [m], step [m], probability, l, w, h ranges [m],
# stands on the sidewalk (the values of envs.roadside.place_clutter's items)
ITEMS = (
    ("Pole", "box", 0.4, roadside.POLE_STEP, 1.0, (0.2, 0.2), (0.2, 0.2), (6.0, 8.0), True),
    ("Trunk", "box", roadside.SIDEWALK_WIDTH - 0.9, roadside.TREE_STEP, roadside.TREE_PROB,
     (0.25, 0.4), (0.25, 0.4), (1.8, 3.0), True),
    ("Vegetation", "foliage", roadside.SIDEWALK_WIDTH + 0.9, roadside.HEDGE_STEP,
     roadside.HEDGE_PROB, (2.0, 5.0), (1.0, 1.6), (1.0, 2.5), False),
)


def extended_path(xy: np.ndarray, yaw: np.ndarray) -> shapely.LineString:
    """The ego path (world x, y per frame), without standstill repeats, extended by
    ``EXTEND`` metres before its start and after its end along the first and last
    heading."""
    keep = [0]
    for k in range(1, len(xy)):
        if np.linalg.norm(xy[k] - xy[keep[-1]]) >= 0.5:
            keep.append(k)
    pts = xy[keep]
    head0 = np.array([np.cos(yaw[0]), np.sin(yaw[0])])
    head1 = np.array([np.cos(yaw[keep[-1]]), np.sin(yaw[keep[-1]])])
    line = np.concatenate([[pts[0] - EXTEND * head0], pts, [pts[-1] + EXTEND * head1]])
    return shapely.simplify(shapely.LineString(line), 0.2)


def _along(line: shapely.LineString, step: float, rng: np.random.Generator | None):
    """Points every ``step`` metres along a line (jittered by 15 % with ``rng``), and the
    line's heading there."""
    s = np.arange(step / 2, line.length, step)
    if rng is not None:
        s = np.clip(s + rng.uniform(-0.15, 0.15, s.shape) * step, 0.0, line.length)
    pts = shapely.get_coordinates(shapely.line_interpolate_point(line, s))
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(line, s + 0.5))
    back = shapely.get_coordinates(shapely.line_interpolate_point(line, s - 0.5))
    d = ahead - back
    return pts, np.arctan2(d[:, 1], d[:, 0])


def _side_line(path: shapely.LineString, offset: float) -> shapely.LineString | None:
    """The parallel of the path ``offset`` metres to its left (negative: right), or None
    where the offset curve falls apart (a path tighter than the offset)."""
    line = shapely.offset_curve(path, offset, join_style="round")
    if isinstance(line, shapely.MultiLineString):
        line = max(line.geoms, key=lambda g: g.length)
    return line if isinstance(line, shapely.LineString) and line.length > 1.0 else None


def _sidewalks(path: shapely.LineString, kerb: float, side: float, blocked) -> list:
    """Sidewalk boxes behind one kerb, interrupted wherever a labelled object stands."""
    line = _side_line(path, side * (kerb + roadside.SIDEWALK_WIDTH / 2))
    if line is None:
        return []
    pts, heading = _along(line, roadside.SIDEWALK_STEP, None)
    if len(pts) < 2:
        return []
    polys = roadside.footprints(pts, heading, np.full(len(pts), roadside.SIDEWALK_STEP),
                                np.full(len(pts), roadside.SIDEWALK_WIDTH))
    free = ~shapely.intersects(polys, blocked)
    out = []
    for run in roadside.runs(free, np.zeros(len(pts), np.int64)):
        out.extend(barrier_segments(pts[run], height=roadside.CURB_HEIGHT,
                                    thickness=roadside.SIDEWALK_WIDTH, category="Sidewalk",
                                    max_length=8.0))
    return out


def _items(path: shapely.LineString, kerb: float, side: float, blocked,
           rng: np.random.Generator) -> list[Actor]:
    """Poles, trees and hedges behind one kerb (see ``ITEMS``)."""
    out: list[Actor] = []
    for category, shape, offset, step, prob, l_rng, w_rng, h_rng, raised in ITEMS:
        line = _side_line(path, side * (kerb + offset))
        if line is None:
            continue
        pts, heading = _along(line, step, rng)
        n = len(pts)
        lwh = np.column_stack([rng.uniform(*l_rng, n), rng.uniform(*w_rng, n),
                               rng.uniform(*h_rng, n)])
        wanted = rng.uniform(size=n) < prob
        polys = roadside.footprints(pts, heading, lwh[:, 0], lwh[:, 1])
        keep = wanted & ~shapely.intersects(polys, blocked)
        base = roadside.CURB_HEIGHT if raised else 0.0
        crown = np.column_stack([rng.uniform(2.5, 5.0, n), rng.uniform(2.5, 5.0, n),
                                 rng.uniform(2.0, 4.0, n)])
        for k in np.flatnonzero(keep):
            (x, y), (ll, ww, hh) = pts[k], lwh[k]
            out.append(Actor(0, category, [x, y, base + hh / 2, ll, ww, hh, heading[k]], shape))
            if category == "Trunk":  # a porous crown on each trunk
                cl, cw, ch = crown[k]
                top = base + hh - 0.3
                out.append(Actor(0, "Vegetation", [x, y, top + ch / 2, cl, cw * 0.9, ch,
                                                   heading[k]], "foliage"))
    return out


def roadside_world(path_xy: np.ndarray, path_yaw: np.ndarray, object_boxes_world: np.ndarray,
                   seed: int) -> tuple[Actor, ...]:
    """Static structures along the ego path (module doc), seeded.

    Args:
        path_xy: ``(F, 2)`` ego positions (world frame) of every frame.
        path_yaw: ``(F,)`` ego headings [rad].
        object_boxes_world: ``(M, 7)`` every labelled box of the sequence (world frame).
        seed: the draws' seed.
    """
    rng = np.random.default_rng(seed)
    path = extended_path(np.asarray(path_xy, float), np.asarray(path_yaw, float))
    boxes = np.asarray(object_boxes_world, float).reshape(-1, 7)
    taken = roadside.footprints(boxes[:, :2], boxes[:, 6], boxes[:, 3] + 2 * KEEP_CLEAR,
                                boxes[:, 4] + 2 * KEEP_CLEAR)
    road = shapely.buffer(path, RIGHT_KERB - 0.1)
    blocked = shapely.union_all([road, *taken]) if len(taken) else road
    shapely.prepare(blocked)
    out: list[Actor] = []
    for kerb, side in ((RIGHT_KERB, -1.0), (LEFT_KERB, 1.0)):
        out += _sidewalks(path, kerb, side, blocked)
        out += _items(path, kerb, side, blocked, rng)
    return tuple(Actor(i, a.category, a.box, a.shape) for i, a in enumerate(out))
