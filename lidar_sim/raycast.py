"""Ray casting a :class:`Scene` with Embree (embreex), with per-point labels.

How a scan is made:

* The actors within reach (bounding sphere closer than ``max_range``) are one merged
  Embree triangle geometry, and the structures another (cached, :mod:`lidar_sim.static`):
  a hit's ``primID`` names the triangle, a per-triangle table its owner.
  Actor geometry is moved into the **sensor frame** before casting: Embree is float32 and
  world x reaches kilometres, while sensor-frame coordinates stay within ``max_range``.
* The ground is the analytic plane ``z = ground_z`` (exact and free): its distance
  along each ray is the initial ``tfar`` given to Embree, so Embree only reports
  geometry in front of the ground, and a ray with no geometry hit but a finite ground
  distance is a ground return.
* Each Embree hit's range is recomputed in float64 from the hit triangle's plane, so
  points lie on the mesh to float64 precision (Embree's float32 answer only picks the
  triangle).
* Range noise (Gaussian, ``range_noise_sigma``, along the ray) and dropout come from
  the ``rng`` given; returns outside ``[min_range, max_range]`` (after noise) are
  discarded.

Intensity model: ``reflectance * |cos(incidence)|``, clipped to [0, 1], where
``reflectance`` is the actor's material value (per category by default, see
``scene.REFLECTANCE``; ground 0.15) and the incidence angle is between the ray and the
surface normal.

Sensor inside an actor: Embree sees back faces, so a sensor inside a (not excluded)
actor's mesh gets that actor's inside walls on every ray: returns beyond ``min_range``
are kept and labelled with that actor's id. Pass the ego's id in ``exclude_ids`` so
its own body never appears; ``Scan.sensor_inside`` lists the actors (not excluded)
whose box contains the sensor, so callers can detect the case.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from embreex import mesh_construction, rtcore_scene
from numba import njit

from lidar_sim.errors import LidarSimError
from lidar_sim.returns import measure
from lidar_sim.scene import REFLECTANCE, Actor, Scene, world_to_box
from lidar_sim.shapes import shape_template
from lidar_sim.spec import LidarSpec
from lidar_sim.static import cast_static, ground_flags, plane_hits, static_scene
from lidar_sim.terrain_cast import cast_terrain
from lidar_sim.transforms import apply_rigid


@dataclass(frozen=True, eq=False)
class Scan:
    """One LiDAR revolution, sensor frame (x forward, y left, z up).

    Points are in firing order (azimuth step, then beam).

    Attributes:
        points: ``(N, 4)`` float32 x, y, z [m], intensity in [0, 1].
        instance: ``(N,)`` int32 actor id, -1 for ground and structures.
        ground: ``(N,)`` bool, True for ground-plane returns.
        ring: ``(N,)`` int16 beam index into ``spec.elevations_deg``.
        azimuth_index: ``(N,)`` int32 firing step (0 .. azimuth_steps - 1).
        range: ``(N,)`` float32 measured range [m] (with noise).
        time_offset: ``(N,)`` float32 firing time relative to the forward-facing step [s].
        sensor_inside: ids of actors (not excluded) whose box contains the sensor.
        deskewed: rolling-shutter scans only (else None): ``(N, 3)`` float32, where each
            point's surface is at the scan's reference time, in the reference sensor
            frame (ego and object motion during the sweep removed).
    """

    points: np.ndarray
    instance: np.ndarray
    ground: np.ndarray
    ring: np.ndarray
    azimuth_index: np.ndarray
    range: np.ndarray
    time_offset: np.ndarray
    sensor_inside: tuple[int, ...] = ()
    deskewed: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    @property
    def xyz(self) -> np.ndarray:
        """``(N, 3)`` float32 point coordinates, sensor frame."""
        return self.points[:, :3]


def check_pose(pose: np.ndarray, what: str = "sensor pose") -> np.ndarray:
    """Validate a 4x4 rigid transform and return it as float64."""
    try:
        t = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError):
        raise LidarSimError(f"{what} is not numeric") from None
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise LidarSimError(f"{what} must be a finite 4x4 matrix, got shape {t.shape}")
    rot = t[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise LidarSimError(f"{what}: the 3x3 block is not a rotation")
    if not np.allclose(t[3], [0, 0, 0, 1]):
        raise LidarSimError(f"{what}: last row must be [0, 0, 0, 1]")
    return t


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise LidarSimError(
        f"rng must be a numpy Generator or an integer seed, got {type(rng).__name__}"
    )


def _reachable(actors: Sequence[Actor], origin: np.ndarray, max_range: float) -> list[Actor]:
    """Actors whose bounding sphere comes within ``max_range`` of ``origin``."""
    if not actors:
        return []
    boxes = np.stack([a.box for a in actors])
    gap = np.linalg.norm(boxes[:, :3] - origin, axis=1) - 0.5 * np.linalg.norm(
        boxes[:, 3:6], axis=1
    )
    return [actors[i] for i in np.flatnonzero(gap <= max_range)]


def _sensor_meshes(geoms: list[Actor], origin: np.ndarray, rot: np.ndarray):
    """Vertices of every geometry in the sensor frame (list of (V, 3) float64), faces, and the
    planes (unit normal (T, 3), offset (T,)) of all triangles, concatenated in geometry order."""
    verts: list[np.ndarray] = [None] * len(geoms)  # type: ignore[list-item]
    by_shape: dict[str, list[int]] = {}
    for i, a in enumerate(geoms):
        by_shape.setdefault(a.shape, []).append(i)
    for shape, members in by_shape.items():
        v_unit, _ = shape_template(shape)
        boxes = np.stack([geoms[i].box for i in members])
        c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
        local = v_unit[None] * boxes[:, None, 3:6]  # (K, V, 3)
        world = np.stack(
            [c[:, None] * local[..., 0] - s[:, None] * local[..., 1],
             s[:, None] * local[..., 0] + c[:, None] * local[..., 1], local[..., 2]], axis=-1,
        ) + boxes[:, None, :3]  # fmt: skip
        sensor = apply_rigid(rot.T, -(rot.T @ origin), world.reshape(-1, 3))  # R^T (v - o)
        sensor = sensor.reshape(world.shape)
        for k, i in enumerate(members):
            verts[i] = sensor[k]
    faces = [a.faces for a in geoms]
    tris = np.concatenate([v[f] for v, f in zip(verts, faces, strict=True)])  # (T, 3, 3)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = np.einsum("ij,ij->i", n, tris[:, 0])
    offsets = np.cumsum([0] + [len(f) for f in faces])
    return verts, faces, n, d, offsets


def merged_mesh(verts: Sequence[np.ndarray], faces: Sequence[np.ndarray]):
    """One Embree scene holding the given meshes as a single geometry, and the mesh index of
    each of its triangles (``(T,)`` int32, triangles in mesh order): with one geometry a
    hit's ``primID`` alone names the triangle, so the cheapest query suffices."""
    base = np.cumsum([0] + [len(v) for v in verts[:-1]])
    v_all = np.concatenate(verts).astype(np.float32)
    f_all = np.concatenate([f + b for f, b in zip(faces, base, strict=True)]).astype(np.int32)
    e_scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(e_scene, v_all, f_all)
    owner = np.repeat(np.arange(len(faces), dtype=np.int32), [len(f) for f in faces])
    return e_scene, owner


@dataclass(frozen=True, eq=False)
class _Rays:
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
def _ray_arrays(spec: LidarSpec) -> _Rays:
    dirs = spec.ray_directions()
    az, ring = np.divmod(np.arange(len(dirs)), spec.n_beams)
    cols = tuple(np.ascontiguousarray(dirs[:, k]) for k in range(3))
    return _Rays(
        dirs=dirs,
        cols=cols,
        cols32=tuple(c.astype(np.float32) for c in cols),
        dirs32=np.ascontiguousarray(dirs, np.float32),
        zeros32=np.zeros((len(dirs), 3), np.float32),
        ring=ring.astype(np.int16),
        azimuth=az.astype(np.int32),
        time=spec.time_offsets()[az].astype(np.float32),
    )


_CULL_MARGIN = 1e-4  # [rad] widening of each actor's angular extent (float32 Embree)


def actor_rays(spec: LidarSpec, verts_sensor: Sequence[np.ndarray]) -> np.ndarray | None:
    """Indices (ascending) of the rays of ``spec`` that can meet one of the meshes whose
    sensor-frame vertices are given (None: every ray may, e.g. the sensor is above one).

    A mesh's azimuths span those of its vertices (its horizontal projection is seen from
    outside its bounding circle, under 180 deg); its elevations lie between
    ``atan2(z, r)`` of its lowest and highest vertex z and the nearest and farthest
    horizontal distance ``r`` of that circle. The union of these angular rectangles over
    the meshes, widened by ``_CULL_MARGIN``, holds every ray that can hit: casting only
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
    e_hi = np.arctan2(z_hi, np.where(z_hi > 0, r_lo, r_hi)) + _CULL_MARGIN
    e_lo = np.arctan2(z_lo, np.where(z_lo < 0, r_lo, r_hi)) - _CULL_MARGIN
    az_c = np.arctan2(cy, cx)
    rel = (np.arctan2(v[:, 1], v[:, 0]) - az_c[own] + np.pi) % (2 * np.pi) - np.pi
    az_lo = az_c + np.minimum.reduceat(rel, starts) - _CULL_MARGIN
    az_hi = az_c + np.maximum.reduceat(rel, starts) + _CULL_MARGIN
    steps = spec.azimuth_steps
    # firing step a looks at azimuth pi - 2 pi a / steps (spec.azimuths_rad)
    a0 = np.floor((np.pi - az_hi) * steps / (2 * np.pi)).astype(np.int64)
    a1 = np.ceil((np.pi - az_lo) * steps / (2 * np.pi)).astype(np.int64)
    el = np.radians(np.asarray(spec.elevations_deg))
    beams = (el[None, :] >= e_lo[:, None]) & (el[None, :] <= e_hi[:, None])
    mask = np.zeros((steps, spec.n_beams), bool)
    for k in np.flatnonzero(beams.any(axis=1)):
        lo, hi = a0[k] % steps, a1[k] - (a0[k] - a0[k] % steps)  # lo in [0, steps)
        mask[lo: min(hi, steps - 1) + 1] |= beams[k]
        if hi >= steps:  # wraps past the last step
            mask[: hi - steps + 1] |= beams[k]
    return np.flatnonzero(mask.reshape(-1))


def _empty_scan(inside: tuple[int, ...], deskewed: bool = False) -> Scan:
    return Scan(
        np.zeros((0, 4), np.float32), np.zeros(0, np.int32), np.zeros(0, bool),
        np.zeros(0, np.int16), np.zeros(0, np.int32), np.zeros(0, np.float32),
        np.zeros(0, np.float32), inside, np.zeros((0, 3), np.float32) if deskewed else None,
    )  # fmt: skip


def cast_scan(
    scene: Scene,
    spec: LidarSpec,
    sensor_pose_world: np.ndarray,
    rng: np.random.Generator | int | None,
    exclude_ids: Iterable[int] = (),
) -> Scan:
    """Cast one full revolution of ``spec`` from ``sensor_pose_world`` into ``scene``.

    Args:
        scene: actors, ground and structures (world frame).
        spec: the sensor.
        sensor_pose_world: ``(4, 4)`` world-from-sensor transform.
        rng: numpy Generator (or integer seed) for range noise and dropout; the same
            seed gives the same bytes.
        exclude_ids: actor ids that are not drawn (the ego's own body).

    Returns:
        The scan; empty (N = 0) when nothing is hit.
    """
    if not isinstance(scene, Scene):
        raise LidarSimError(f"scene must be a lidar_sim.Scene, got {type(scene).__name__}")
    if not isinstance(spec, LidarSpec):
        raise LidarSimError(f"spec must be a lidar_sim.LidarSpec, got {type(spec).__name__}")
    pose = check_pose(sensor_pose_world)
    gen = _as_rng(rng)
    rot, origin = pose[:3, :3], pose[:3, 3]
    excluded = {int(i) for i in exclude_ids}

    actors = [a for a in scene.actors if a.actor_id not in excluded]
    inside = tuple(
        a.actor_id for a in actors
        if np.all(np.abs(world_to_box(a.box, origin[None])[0]) <= a.box[3:6] / 2)
    )  # fmt: skip
    geoms = _reachable(actors, origin, spec.max_range)
    labels = [a.actor_id for a in geoms]

    rays = _ray_arrays(spec)  # sensor frame
    n_rays = len(rays.dirs)
    rough = scene.terrain is not None and scene.terrain.rough and scene.ground_z is not None
    # `t_all` / `cos_all` hold each ray's exact range and cos(incidence) to its first hit.
    if scene.ground_z is not None and not rough:
        # The ground n_w . p = offset (level: n_w = +z, offset = ground_z; or a sloped
        # terrain), its normal seen from the sensor: n_g = R^T n_w.
        if scene.terrain is None:
            n_w, offset = np.array([0.0, 0.0, 1.0]), scene.ground_z
        else:
            n_w, offset = scene.terrain.plane(scene.ground_z)
        n_g = rot.T @ n_w  # no `@` on the rays: see transforms.apply_rigid
        cx, cy, cz = rays.cols
        cos_all = cx * n_g[0] + cy * n_g[1] + cz * n_g[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_all = (offset - float(n_w @ origin)) / cos_all
        ground_hit = (t_all > 0) & (t_all <= spec.max_range)
        tmax = np.where(ground_hit, t_all, spec.max_range).astype(np.float32)
    else:  # no ground, or a rough terrain (its exact lattice walk)
        cos_all = np.zeros(n_rays)
        t_all = np.full(n_rays, np.inf)
        if rough:
            cast_terrain(scene.terrain, scene.ground_z, origin, rot, rays.cols,
                         spec.max_range, t_all, cos_all)
            ground_hit = t_all < np.inf
            # float32: Embree searches in front of the terrain (hits are within max_range)
            tmax = np.minimum(t_all, spec.max_range).astype(np.float32)
        else:
            ground_hit = np.zeros(n_rays, bool)
            tmax = np.full(n_rays, spec.max_range, np.float32)

    # Structures: the cached world-anchored static scene.
    n_act = len(geoms)
    geom_id = np.full(n_rays, -1, np.int32)
    static = static_scene(scene, origin, spec.max_range)
    members: tuple[Actor, ...] = ()
    if static is not None:
        members = static.members
        cast_static(static, origin, rot, rays, spec, tmax, t_all, cos_all, geom_id,
                    ground_hit, n_act)

    if geoms:  # moving actors: moved into the sensor frame, one Embree mesh for all
        verts, faces, plane_n, plane_d, _ = _sensor_meshes(geoms, origin, rot)
        e_scene, owner = merged_mesh(verts, faces)
        # Only the rays that can meet an actor; Embree searches only in front of the
        # ground and static hits (tfar).
        cand = actor_rays(spec, verts)
        if cand is None:
            origins, dirs, dists = rays.zeros32, rays.dirs32, tmax
        else:
            origins, dirs = rays.zeros32[: len(cand)], np.take(rays.dirs32, cand, axis=0)
            dists = np.take(tmax, cand)
        prim = e_scene.run(origins, dirs, dists=dists, output=0)  # triangle index, -1: none
        # Exact float64 range from the hit triangle's plane (Embree only picks it).
        flat = plane_hits(np.arange(n_rays) if cand is None else cand, prim, *rays.cols,
                          np.eye(3), np.zeros(3), *plane_n.T, plane_d, owner, 0, t_all,
                          cos_all, geom_id, ground_hit, tmax)
        if len(flat):  # a ray in its triangle's plane: Embree's own distance
            ray = flat if cand is None else cand[flat]
            t_all[ray] = e_scene.run(origins[flat], dirs[flat], dists=dists[flat],
                                     query="DISTANCE")
    returned = ground_hit | (geom_id >= 0)
    everything = list(geoms) + list(members)
    refl = np.array([a.material_reflectance for a in everything] + [REFLECTANCE["Ground"]])
    label_of = np.array(labels + [-1] * len(members) + [-1], np.int32)
    ground_of = np.concatenate([np.zeros(n_act, bool), ground_flags(members), [True]])
    return assemble_scan(spec, gen, returned, t_all, cos_all, geom_id, refl, label_of, inside,
                         ground_of=ground_of)


def assemble_scan(
    spec: LidarSpec,
    gen: np.random.Generator,
    returned: np.ndarray,
    t_all: np.ndarray,
    cos_all: np.ndarray,
    geom_id: np.ndarray,
    refl: np.ndarray,
    label_of: np.ndarray,
    inside: tuple[int, ...],
    deskew=None,
    ground_of: np.ndarray | None = None,
) -> Scan:
    """Noise, dropout, range limits and the :class:`Scan` arrays from per-ray hit results.

    Args:
        returned: ``(R,)`` bool, the ray hit something; ``t_all`` its exact range,
            ``cos_all`` cos(incidence), ``geom_id`` the geometry index (-1 ground).
        refl, label_of: reflectance and instance label per geometry, ground last.
        deskew: optional ``f(ray_idx, range, geom_idx) -> (N, 3)`` for rolling-shutter scans.
        ground_of: per geometry (ground last), True where its points are ground; None:
            only the ground itself.
    """
    rays = _ray_arrays(spec)
    idx = np.flatnonzero(returned)
    if len(idx) == 0:
        return _empty_scan(inside, deskew is not None)

    g = np.take(geom_id, idx)  # -1 (ground) indexes the last entry of per-geometry tables
    idx, g, rng_m, intensity = measure(spec, gen, idx, g, t_all, cos_all, refl, rays.ring)
    if ground_of is None:
        ground_of = np.zeros(len(label_of), bool)
        ground_of[-1] = True
    n = len(idx)
    points = np.empty((n, 4), np.float32)
    ring, azimuth = np.empty(n, np.int16), np.empty(n, np.int32)
    r32, time_offset = np.empty(n, np.float32), np.empty(n, np.float32)
    instance, ground = np.empty(n, np.int32), np.empty(n, bool)
    _fill_scan(idx, g, rng_m, intensity, *rays.cols32, rays.ring, rays.azimuth, rays.time,
               np.asarray(label_of, np.int32), np.asarray(ground_of, bool),
               points, ring, azimuth, r32, time_offset, instance, ground)
    return Scan(
        points=points,
        instance=instance,
        ground=ground,
        ring=ring,
        azimuth_index=azimuth,
        range=r32,
        time_offset=time_offset,
        sensor_inside=inside,
        deskewed=None if deskew is None else deskew(idx, rng_m, g).astype(np.float32),
    )


@njit(cache=True, nogil=True)
def _fill_scan(idx, g, rng_m, intensity, dx, dy, dz, ring_of, azimuth_of, time_of, label_of,
               ground_of, points, ring, azimuth, r32, time_offset, instance, ground):
    """The :class:`Scan` arrays of the returns ``idx`` (rays) in one pass: each point is the
    float32 product of its ray's float32 direction and float32 range (within 2 ulp of the
    float64 point); ``g`` indexes the per-geometry tables (-1: the ground, last)."""
    for n in range(len(idx)):
        ray = idx[n]
        r = np.float32(rng_m[n])
        points[n, 0] = dx[ray] * r
        points[n, 1] = dy[ray] * r
        points[n, 2] = dz[ray] * r
        points[n, 3] = intensity[n]
        r32[n] = r
        ring[n] = ring_of[ray]
        azimuth[n] = azimuth_of[ray]
        time_offset[n] = time_of[ray]
        instance[n] = label_of[g[n]]
        ground[n] = ground_of[g[n]]
