"""The static structures of a scene, cast from a cached Embree scene anchored in the world.

Structures never move, so their Embree geometry is built once per *anchor* (the sensor
position snapped to a ``SNAP`` m lattice) and reused while the sensor stays near it,
instead of being moved into the sensor frame and rebuilt every frame as the moving
actors are. Coordinates are relative to the anchor: small enough for Embree's float32 (as
the sensor frame is for actors). The geometry kept covers everything within
``max_range + SNAP`` of the anchor, so every ray of a sensor near the anchor sees all of
it. As for actors, Embree only picks the triangle: the range is recomputed in float64
from that triangle's plane. (A rough terrain is not in it: it is walked exactly by
:mod:`lidar_sim.terrain_cast`.)
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numba import njit

from lidar_sim.meshes import merged_mesh, meshes_in_frame, reachable, triangle_planes
from lidar_sim.rays import CULL_MARGIN, RayArrays, firing_steps, plane_hits
from lidar_sim.scene import GROUND_CATEGORIES, Actor, Scene
from lidar_sim.spec import LidarSpec

SNAP = 25.0  # [m] anchor lattice
CACHE_SIZE = 8  # scenes kept: a few specs (their reach differs) or structure sets at once


@dataclass(frozen=True, eq=False)
class StaticScene:
    """A built static scene: Embree scene, triangle planes (anchor frame), and per triangle
    the index of its structure in ``members``."""

    anchor: np.ndarray
    members: tuple[Actor, ...]
    embree: object
    plane_n: tuple[np.ndarray, np.ndarray, np.ndarray]  # x, y, z of the unit normals (T,)
    plane_d: np.ndarray  # (T,)
    owner: np.ndarray  # (T,) int32
    corners: np.ndarray  # (K, 8, 3) box corners of the members (anchor frame)
    box_centre: np.ndarray  # (K, 3)
    box_half: np.ndarray  # (K, 3) half sizes
    box_cos_sin: np.ndarray  # (K, 2) cos, sin of the yaw


_CACHE: OrderedDict[tuple, tuple[tuple, StaticScene | None]] = OrderedDict()


def anchor_of(origin_world: np.ndarray) -> np.ndarray:
    """The anchor of a sensor position: x, y snapped to the ``SNAP`` lattice, z = 0."""
    return np.array([np.round(origin_world[0] / SNAP) * SNAP,
                     np.round(origin_world[1] / SNAP) * SNAP, 0.0])


def static_scene(scene: Scene, origin_world: np.ndarray, max_range: float) -> StaticScene | None:
    """The cached static scene for a sensor at ``origin_world`` (None: no structure in
    reach)."""
    if not scene.structures:
        return None
    anchor = anchor_of(origin_world)
    reach = max_range + SNAP
    key = (id(scene.structures), float(anchor[0]), float(anchor[1]), float(reach))
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is scene.structures:
        _CACHE.move_to_end(key)
        return hit[1]
    built = _build(scene, anchor, reach)
    _CACHE[key] = (scene.structures, built)  # strong ref: the id stays unique
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return built


def _build(scene: Scene, anchor: np.ndarray, reach: float) -> StaticScene | None:
    members = tuple(reachable(scene.structures, anchor, reach))
    if not members:
        return None
    v, f = meshes_in_frame(members, anchor, np.eye(3))
    n, d = triangle_planes(v, f)
    e_scene, owner = merged_mesh(v, f)
    cols = tuple(np.ascontiguousarray(n[:, k]) for k in range(3))  # gathers: 2x faster
    boxes = np.stack([a.box for a in members])
    cs = np.column_stack([np.cos(boxes[:, 6]), np.sin(boxes[:, 6])])
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    local = signs[None] * boxes[:, None, 3:6] / 2  # (K, 8, 3)
    corners = np.stack([cs[:, None, 0] * local[..., 0] - cs[:, None, 1] * local[..., 1],
                        cs[:, None, 1] * local[..., 0] + cs[:, None, 0] * local[..., 1],
                        local[..., 2]], axis=-1) + (boxes[:, None, :3] - anchor)
    return StaticScene(anchor, members, e_scene, cols, d, owner, corners,
                       boxes[:, :3] - anchor, boxes[:, 3:6] / 2, cs)


SECTOR = 4  # azimuth steps per sector of the ray culling


def static_rays(static: StaticScene, o_rel: np.ndarray, rot: np.ndarray, elevation: np.ndarray,
                ring: np.ndarray, azimuth_index: np.ndarray, azimuth_steps: int,
                tmax: np.ndarray) -> np.ndarray:
    """Indices (ascending) of the rays that can meet a structure of ``static`` before their
    ``tmax``.

    Per sector of ``SECTOR`` azimuth steps and per beam: the nearest distance from the
    sensor to the box of a structure that can be seen in that sector at that beam's
    elevation. A ray whose ``tmax`` (the ground or terrain in front of it) is shorter than
    that distance cannot hit a structure. A box is seen within the azimuths of its corners
    (sensor frame) unless the sensor's vertical axis passes through it (then in every
    sector), and within the elevations ``asin(z / |p|)`` allows for ``z`` between its lowest
    and highest corner and ``|p|`` between its distance and its farthest corner's.

    Args:
        o_rel: sensor position, anchor frame; rot: world-from-sensor rotation.
        elevation: per beam, its elevation [rad] (sensor frame); ring: per ray, its beam;
            azimuth_index: per ray, its firing step; tmax: per ray, the longest range
            searched (float32).
    """
    q = o_rel[None] - static.box_centre  # sensor in each box frame: distance to the box
    c, s = static.box_cos_sin[:, 0], static.box_cos_sin[:, 1]
    q_box = np.abs(np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1],
                                    q[:, 2]]))
    dist = np.linalg.norm(np.maximum(q_box - static.box_half, 0.0), axis=1)
    v = (static.corners - o_rel) @ rot  # (K, 8, 3) sensor frame: R^T (p - o)
    az = np.arctan2(v[..., 1], v[..., 0])
    az_c = np.arctan2(v[..., 1].mean(axis=1), v[..., 0].mean(axis=1))
    rel = (az - az_c[:, None] + np.pi) % (2 * np.pi) - np.pi
    lo, hi = rel.min(axis=1) - CULL_MARGIN, rel.max(axis=1) + CULL_MARGIN
    around = hi - lo >= np.pi - 1e-3  # the sensor's axis may pass through the box
    z_top, z_bot = v[..., 2].max(axis=1), v[..., 2].min(axis=1)
    far = np.linalg.norm(v, axis=2).max(axis=1)
    inside = dist <= 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        e_top = np.arcsin(np.clip(z_top / np.where(z_top > 0, dist, far), -1.0, 1.0))
        e_bot = np.arcsin(np.clip(z_bot / np.where(z_bot < 0, dist, far), -1.0, 1.0))
    e_top = np.where(inside, np.pi / 2, e_top)  # the sensor in the box: every elevation
    e_bot = np.where(inside, -np.pi / 2, e_bot)
    a0, a1 = firing_steps(az_c + lo, az_c + hi, azimuth_steps)
    n_sec = -(-azimuth_steps // SECTOR)
    s0, s1 = np.floor_divide(a0, SECTOR), np.floor_divide(a1, SECTOR)
    s0 = np.where(around, 0, s0)
    s1 = np.where(around, n_sec - 1, np.minimum(s1, s0 + n_sec - 1))
    near = np.full((n_sec, len(elevation)), np.inf)
    return _cull(s0, s1, dist, e_bot - CULL_MARGIN, e_top + CULL_MARGIN,
                 np.asarray(elevation, float), near, ring, azimuth_index, tmax, SECTOR,
                 CULL_MARGIN)


@njit(cache=True, nogil=True)
def _cull(s0, s1, dist, e_lo, e_hi, elevation, near, ring, azimuth_index, tmax, sector, margin):
    """Fill ``near[sector, beam]`` from the boxes' sectors ``s0..s1`` (wrapped) and
    elevation bounds; return the rays with ``tmax >= near - margin``."""
    n_sec, n_beams = near.shape
    for k in range(len(dist)):
        for b in range(n_beams):
            if e_lo[k] <= elevation[b] <= e_hi[k]:
                for s in range(s0[k], s1[k] + 1):
                    sw = s % n_sec
                    if dist[k] < near[sw, b]:
                        near[sw, b] = dist[k]
    out = np.empty(len(ring), np.int64)
    m = 0
    for r in range(len(ring)):
        if tmax[r] >= near[azimuth_index[r] // sector, ring[r]] - margin:
            out[m] = r
            m += 1
    return out[:m]


def cast_static(static: StaticScene, origin_world: np.ndarray, rot: np.ndarray,
                rays: RayArrays, spec: LidarSpec, tmax: np.ndarray, t_all: np.ndarray,
                cos_all: np.ndarray, geom_id: np.ndarray, ground_hit: np.ndarray,
                first_id: int) -> None:
    """Each ray's static hit before ``tmax``, written into the per-ray arrays: exact range
    ``t_all``, cos(incidence) ``cos_all``, ``geom_id`` = ``first_id`` + the structure's index
    in ``static.members``, ``ground_hit`` cleared and ``tmax`` shortened to the hit.

    ``rays``: the spec's per-ray arrays (:func:`lidar_sim.rays.ray_arrays`); ``rot`` is the
    world-from-sensor rotation. Only the rays :func:`static_rays` keeps are cast. Only
    Embree's input is float32: the range is recomputed in float64 from the hit
    triangle's plane, with the float64 direction of that ray."""
    o_rel = origin_world - static.anchor
    cand = static_rays(static, o_rel, rot, _elevations(spec), rays.ring, rays.azimuth,
                       spec.azimuth_steps, tmax)
    n = len(cand)
    d32 = np.empty((n, 3), np.float32)  # world axes, for Embree only
    _world_dirs(cand, *rays.cols32, rot.astype(np.float32), d32)
    origins = np.empty((n, 3), np.float32)
    origins[:] = o_rel.astype(np.float32)
    dists = np.take(tmax, cand)
    prim = static.embree.run(origins, d32, dists=dists, output=0)  # one geometry: primID
    flat = plane_hits(cand, prim, *rays.cols, np.asarray(rot, np.float64), o_rel,
                      *static.plane_n, static.plane_d, static.owner, first_id,
                      t_all, cos_all, geom_id, ground_hit, tmax)
    if len(flat):  # a ray in its triangle's plane: Embree's own distance
        t = static.embree.run(origins[flat], d32[flat], dists=dists[flat], query="DISTANCE")
        t_all[cand[flat]] = t
        tmax[cand[flat]] = np.minimum(tmax[cand[flat]], t.astype(np.float32))


@njit(cache=True, nogil=True)
def _world_dirs(cand, sx, sy, sz, rot32, out):
    """``out[n] = rot32 @ (sx, sy, sz)[cand[n]]`` in float32 (Embree's ray directions)."""
    for n in range(len(cand)):
        r = cand[n]
        x, y, z = sx[r], sy[r], sz[r]
        for k in range(3):
            out[n, k] = x * rot32[k, 0] + y * rot32[k, 1] + z * rot32[k, 2]


def _elevations(spec) -> np.ndarray:
    """Beam elevations [rad] of a spec."""
    return np.radians(np.asarray(spec.elevations_deg))


def ground_flags(members: tuple[Actor, ...]) -> np.ndarray:
    """Per structure: True where its points are ground (``GROUND_CATEGORIES``)."""
    return np.array([a.category in GROUND_CATEGORIES for a in members], bool)
