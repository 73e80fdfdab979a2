"""A sensor's rays, the culling of rays that cannot meet a mesh, and exact hits on planes.

Embree only picks the triangle a ray meets (float32); the range along the ray is
recomputed here in float64 from that triangle's plane, ``t = (d - n . o) / (n . dir)``
(:func:`plane_range`), so points lie on the mesh to float64 precision. A ray lying in its
triangle's plane (``|n . dir| <= 1e-9``) keeps Embree's own distance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from embreex import mesh_construction
from numba import njit

from lidar_sim.meshes import embree_scene, triangle_planes
from lidar_sim.spec import LidarSpec

CULL_MARGIN = 1e-4  # [rad], [m]: widening of every bound of the ray culling (float32 Embree)
FLAT_COS = 1e-9  # |cos(incidence)| at or below which a ray lies in its triangle's plane


@dataclass(frozen=True, eq=False)
class RayArrays:
    """Per-ray arrays of a spec, cached (columns kept separate: gathers are 2x faster)."""

    dirs: np.ndarray  # (R, 3) float64 unit directions, sensor frame
    cols: tuple[np.ndarray, np.ndarray, np.ndarray]  # x, y, z of dirs, float64
    cols32: tuple[np.ndarray, np.ndarray, np.ndarray]  # the same, float32
    dirs32: np.ndarray  # (R, 3) float32 for Embree
    zeros32: np.ndarray  # (R, 3) float32 origins for Embree
    ring: np.ndarray  # (R,) int16
    azimuth: np.ndarray  # (R,) int32
    time: np.ndarray  # (R,) float32 firing time offset [s]


@lru_cache(maxsize=8)
def ray_arrays(spec: LidarSpec) -> RayArrays:
    """The per-ray arrays of ``spec`` (firing order: azimuth step, then beam)."""
    dirs = spec.ray_directions()
    az, ring = np.divmod(np.arange(len(dirs)), spec.n_beams)
    cols = tuple(np.ascontiguousarray(dirs[:, k]) for k in range(3))
    return RayArrays(
        dirs=dirs,
        cols=cols,
        cols32=tuple(c.astype(np.float32) for c in cols),
        dirs32=np.ascontiguousarray(dirs, np.float32),
        zeros32=np.zeros((len(dirs), 3), np.float32),
        ring=ring.astype(np.int16),
        azimuth=az.astype(np.int32),
        time=spec.time_offsets()[az].astype(np.float32),
    )


def firing_steps(az_lo: np.ndarray, az_hi: np.ndarray, steps: int):
    """First and last firing step (unwrapped: the last may pass ``steps``, the first may be
    negative) whose azimuth lies in ``[az_lo, az_hi]`` [rad, sensor frame]: firing step
    ``a`` looks at azimuth ``pi - 2 pi a / steps`` (``LidarSpec.azimuths_rad``)."""
    a0 = np.floor((np.pi - az_hi) * steps / (2 * np.pi)).astype(np.int64)
    a1 = np.ceil((np.pi - az_lo) * steps / (2 * np.pi)).astype(np.int64)
    return a0, a1


def actor_rays(spec: LidarSpec, verts_sensor: Sequence[np.ndarray]) -> np.ndarray | None:
    """Indices (ascending) of the rays of ``spec`` that can meet one of the meshes whose
    sensor-frame vertices are given (None: every ray may, e.g. the sensor is above one).

    A mesh's azimuths span those of its vertices (its horizontal projection is seen from
    outside its bounding circle, under 180 deg); its elevations lie between
    ``atan2(z, r)`` of its lowest and highest vertex z and the nearest and farthest
    horizontal distance ``r`` of that circle. The union of these angular rectangles over
    the meshes, widened by ``CULL_MARGIN``, holds every ray that can hit: casting only
    those gives the same hits as casting all rays, at a fraction of the cost (actors fill
    a small part of a scan)."""
    if not verts_sensor:
        return np.zeros(0, np.int64)
    sizes = [len(v) for v in verts_sensor]
    v = np.concatenate(verts_sensor)
    starts = np.cumsum([0] + sizes[:-1])
    cx, cy = (np.add.reduceat(v[:, k], starts) / sizes for k in range(2))
    own = np.repeat(np.arange(len(sizes)), sizes)
    rho = np.sqrt(np.maximum.reduceat((v[:, 0] - cx[own]) ** 2 + (v[:, 1] - cy[own]) ** 2,
                                      starts))
    dist = np.hypot(cx, cy)
    if np.any(dist <= rho * 1.001 + 1e-3):
        return None
    z_lo, z_hi = np.minimum.reduceat(v[:, 2], starts), np.maximum.reduceat(v[:, 2], starts)
    r_lo, r_hi = dist - rho, dist + rho
    e_hi = np.arctan2(z_hi, np.where(z_hi > 0, r_lo, r_hi)) + CULL_MARGIN
    e_lo = np.arctan2(z_lo, np.where(z_lo < 0, r_lo, r_hi)) - CULL_MARGIN
    az_c = np.arctan2(cy, cx)
    rel = (np.arctan2(v[:, 1], v[:, 0]) - az_c[own] + np.pi) % (2 * np.pi) - np.pi
    steps = spec.azimuth_steps
    a0, a1 = firing_steps(az_c + np.minimum.reduceat(rel, starts) - CULL_MARGIN,
                          az_c + np.maximum.reduceat(rel, starts) + CULL_MARGIN, steps)
    el = np.radians(np.asarray(spec.elevations_deg))
    beams = (el[None, :] >= e_lo[:, None]) & (el[None, :] <= e_hi[:, None])
    mask = np.zeros((steps, spec.n_beams), bool)
    for k in np.flatnonzero(beams.any(axis=1)):
        lo, hi = a0[k] % steps, a1[k] - (a0[k] - a0[k] % steps)  # lo in [0, steps)
        mask[lo: min(hi, steps - 1) + 1] |= beams[k]
        if hi >= steps:  # wraps past the last step
            mask[: hi - steps + 1] |= beams[k]
    return np.flatnonzero(mask.reshape(-1))


@njit(cache=True, nogil=True)
def plane_range(nx, ny, nz, d, ox, oy, oz, dx, dy, dz):
    """``(n . dir, d - n . o)`` of a ray ``o + t dir`` and a plane ``n . p = d``: the hit is
    at ``t = (d - n . o) / (n . dir)``, and ``n . dir`` is the cos of the incidence."""
    cos = nx * dx
    cos += ny * dy
    cos += nz * dz
    num = d
    num -= nx * ox
    num -= ny * oy
    num -= nz * oz
    return cos, num


@njit(cache=True, nogil=True)
def plane_hits(cand, prim, sx, sy, sz, rot, origin, nx, ny, nz, plane_d, owner, first_id,
               t_all, cos_all, geom_id, ground_hit, tmax):
    """The exact float64 hits of an Embree cast from one origin, written per ray.

    ``cand[n]`` was cast and hit triangle ``prim[n]`` (-1: nothing) of planes ``n . p = d``
    (columns ``nx, ny, nz``, ``plane_d``), in a frame where the ray starts at ``origin`` with
    direction ``rot @ (sx, sy, sz)[ray]``: ``t_all`` (:func:`plane_range`), ``cos_all``,
    ``geom_id`` (``first_id + owner[tri]``), ``ground_hit`` (cleared) and ``tmax``
    (shortened, float32) are set. Returns the positions ``n`` of the rays that lie in their
    triangle's plane, whose range the caller takes from Embree; their other fields are set
    here."""
    flat = np.empty(len(cand), np.int64)
    n_flat = 0
    for n in range(len(cand)):
        tri = prim[n]
        if tri < 0:
            continue
        ray = cand[n]
        x, y, z = sx[ray], sy[ray], sz[ray]
        dx = x * rot[0, 0] + y * rot[0, 1] + z * rot[0, 2]
        dy = x * rot[1, 0] + y * rot[1, 1] + z * rot[1, 2]
        dz = x * rot[2, 0] + y * rot[2, 1] + z * rot[2, 2]
        cos, num = plane_range(nx[tri], ny[tri], nz[tri], plane_d[tri],
                               origin[0], origin[1], origin[2], dx, dy, dz)
        cos_all[ray] = cos
        geom_id[ray] = first_id + owner[tri]
        ground_hit[ray] = False
        if abs(cos) <= FLAT_COS:
            flat[n_flat] = n
            n_flat += 1
            continue
        t = num / cos
        t_all[ray] = t
        tmax[ray] = min(tmax[ray], np.float32(t))
    return flat[:n_flat]


@njit(cache=True, nogil=True, error_model="numpy")
def plane_ground(sx, sy, sz, n_g, num, max_range, t_all, cos_all, ground_hit, tmax):
    """Every ray's hit on the ground plane, in one pass: ``cos_all = n_g . dir`` (the ground
    normal ``n_g`` in the sensor frame), ``t_all = num / cos_all`` (``num``: the plane's
    offset minus ``n . origin``; +-inf or NaN where the ray is parallel to it, as numpy
    divides), ``ground_hit`` where ``0 < t <= max_range`` and ``tmax`` the float32 range
    searched (``t`` there, else ``max_range``). The same operations, in the same order, as
    the column-wise numpy expression, without its five temporaries."""
    far = np.float32(max_range)
    for r in range(len(sx)):
        cos = sx[r] * n_g[0] + sy[r] * n_g[1] + sz[r] * n_g[2]
        t = num / cos
        hit = t > 0.0 and t <= max_range
        cos_all[r] = cos
        t_all[r] = t
        ground_hit[r] = hit
        tmax[r] = np.float32(t) if hit else far


@njit(cache=True, nogil=True)
def _ray_hits(prim, n, d, origins, dirs, tfar, t, cos):
    """Per hit ``k`` (triangle ``prim[k]``): exact ``t[k]`` and ``cos[k]`` of ray ``k``."""
    for k in range(len(prim)):
        tri = prim[k]
        c, num = plane_range(n[tri, 0], n[tri, 1], n[tri, 2], d[tri], origins[k, 0],
                             origins[k, 1], origins[k, 2], dirs[k, 0], dirs[k, 1], dirs[k, 2])
        cos[k] = c
        t[k] = num / c if abs(c) > FLAT_COS else tfar[k]


def first_hits(verts: np.ndarray, faces: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
               tmax: np.ndarray):
    """Embree first hit of rays (each with its own origin) on one mesh, before ``tmax``.

    Returns the hit mask ``(R,)`` and, per hit ray, the exact range, cos(incidence) and
    triangle index (float64 ranges from :func:`plane_range`)."""
    e_scene = embree_scene()
    mesh_construction.TriangleMesh(e_scene, verts.astype(np.float32), faces)
    res = e_scene.run(
        origins.astype(np.float32), dirs.astype(np.float32), dists=tmax.astype(np.float32),
        output=1,
    )  # fmt: skip
    hit = res["geomID"] >= 0
    prim = res["primID"][hit]
    n, d = triangle_planes([verts], [faces])
    t, cos = np.empty(len(prim)), np.empty(len(prim))
    _ray_hits(prim, n, d, np.ascontiguousarray(origins[hit], np.float64),
              np.ascontiguousarray(dirs[hit], np.float64), res["tfar"][hit], t, cos)
    return hit, t, cos, prim
