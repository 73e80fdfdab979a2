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
from embreex import mesh_construction, rtcore_scene

from lidar_sim.scene import GROUND_CATEGORIES, Actor, Scene

SNAP = 25.0  # [m] anchor lattice
CACHE_SIZE = 4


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
    from lidar_sim.raycast import _reachable, _sensor_meshes

    members = tuple(_reachable(scene.structures, anchor, reach))
    if not members:
        return None
    v, f, _, _, _ = _sensor_meshes(list(members), anchor, np.eye(3))
    base = np.cumsum([0] + [len(x) for x in v[:-1]])
    v_all = np.concatenate(v)
    f_all = np.concatenate([fi + b for fi, b in zip(f, base, strict=True)]).astype(np.int32)
    owner = np.concatenate([np.full(len(fi), k) for k, fi in enumerate(f)])
    tris = v_all[f_all]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = np.einsum("ij,ij->i", n, tris[:, 0])
    e_scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(e_scene, v_all.astype(np.float32), f_all)
    cols = tuple(np.ascontiguousarray(n[:, k]) for k in range(3))  # gathers: 2x faster
    return StaticScene(anchor, members, e_scene, cols, d, owner.astype(np.int32))


def cast_static(static: StaticScene, origin_world: np.ndarray, rot: np.ndarray,
                dirs_sensor: tuple[np.ndarray, ...], dirs_sensor32: tuple[np.ndarray, ...],
                tmax: np.ndarray):
    """Each ray's static hit before ``tmax``: ray indices hit, exact range, cos(incidence)
    and owner (structure index in ``static.members``) of each hit.

    Rays are given in the sensor frame as x, y, z columns (float64, and float32 for
    Embree); ``rot`` is the world-from-sensor rotation. Only Embree's input is float32:
    the range is recomputed in float64 from the hit triangle's plane, with the float64
    direction of that ray."""
    o_rel = origin_world - static.anchor
    n = len(tmax)
    d32 = np.empty((n, 3), np.float32)  # world axes, for Embree only
    tmp = np.empty(n, np.float32)
    for k in range(3):
        np.multiply(dirs_sensor32[0], np.float32(rot[k, 0]), out=d32[:, k])
        d32[:, k] += np.multiply(dirs_sensor32[1], np.float32(rot[k, 1]), out=tmp)
        d32[:, k] += np.multiply(dirs_sensor32[2], np.float32(rot[k, 2]), out=tmp)
    origins = np.empty((n, 3), np.float32)
    origins[:] = o_rel.astype(np.float32)
    res = static.embree.run(origins, d32, dists=tmax, output=1)
    hit = np.flatnonzero(res["geomID"] >= 0)
    tri = np.take(res["primID"], hit)
    sx, sy, sz = (np.take(c, hit) for c in dirs_sensor)
    cos = np.zeros(len(hit))
    num = np.take(static.plane_d, tri)
    for k in range(3):  # world direction k of the hit rays, float64; n . d and n . o
        n_k = np.take(static.plane_n[k], tri)
        cos += n_k * (sx * rot[k, 0] + sy * rot[k, 1] + sz * rot[k, 2])
        num -= n_k * o_rel[k]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / cos
    flat = np.abs(cos) <= 1e-9
    if flat.any():
        t[flat] = np.take(res["tfar"], hit[flat])
    return hit, t, cos, np.take(static.owner, tri)


def ground_flags(members: tuple[Actor, ...]) -> np.ndarray:
    """Per structure: True where its points are ground (``GROUND_CATEGORIES``)."""
    return np.array([a.category in GROUND_CATEGORIES for a in members], bool)
