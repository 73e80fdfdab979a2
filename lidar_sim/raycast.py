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

from collections.abc import Iterable

import numpy as np

from lidar_sim.errors import LidarSimError
from lidar_sim.meshes import containing, merged_mesh, meshes_in_frame, reachable, triangle_planes
from lidar_sim.rays import actor_rays, plane_ground, plane_hits, ray_arrays
from lidar_sim.scan import Scan, as_rng, assemble_scan, check_pose
from lidar_sim.scene import REFLECTANCE, Actor, Scene
from lidar_sim.spec import LidarSpec
from lidar_sim.static import cast_static, ground_flags, static_scene
from lidar_sim.terrain_cast import cast_terrain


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
    gen = as_rng(rng)
    rot, origin = pose[:3, :3], pose[:3, 3]
    excluded = {int(i) for i in exclude_ids}

    actors = [a for a in scene.actors if a.actor_id not in excluded]
    inside = containing(actors, origin)
    geoms = reachable(actors, origin, spec.max_range)
    labels = [a.actor_id for a in geoms]

    rays = ray_arrays(spec)  # sensor frame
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
        cos_all, t_all = np.empty(n_rays), np.empty(n_rays)
        ground_hit, tmax = np.empty(n_rays, bool), np.empty(n_rays, np.float32)
        plane_ground(*rays.cols, n_g, float(offset - float(n_w @ origin)),
                     float(spec.max_range), t_all, cos_all, ground_hit, tmax)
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
        verts, faces = meshes_in_frame(geoms, origin, rot)
        plane_n, plane_d = triangle_planes(verts, faces)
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
