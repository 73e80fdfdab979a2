"""Rolling-shutter (motion-distorted) scans with the de-skewed truth kept.

A spinning LiDAR fires its azimuth steps one after another over a revolution, while the
ego and the other actors keep moving. :func:`cast_scan_rolling` casts every firing step
at its own time ``tau = spec.time_offsets()[step]`` (relative to the scan's reference
time, when the head faces forward), with the sensor pose and every actor's box moved
with constant velocity between the two given states (time 0 and time ``dt``;
negative ``tau`` extrapolates backwards):

* sensor: rotation by the matching fraction of the relative rotation (axis-angle),
  translation linear;
* actor: box centre linear, yaw linear along the shorter way round.

Each actor is cast in its own box frame at every firing time (the ray moves, the mesh
stays put), so the hits are exact for the moving geometry; static structures and the
ground are cast once in the reference sensor frame with moving ray origins. Firing
steps that cannot see an actor (outside its angular extent) are skipped for it.

The returned :class:`Scan` holds, in ``points``, what the sensor reports: each point
in the sensor frame *at its firing time* (the usual distorted cloud), and in
``deskewed`` where the same surface point is at the reference time, in the reference
sensor frame. :func:`lidar_sim.scene_flow` understands such scans: ``points + flow``
lands at the surface point's place at the next state.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from lidar_sim.errors import LidarSimError
from lidar_sim.meshes import containing, meshes_in_frame, reachable
from lidar_sim.rays import first_hits, ray_arrays
from lidar_sim.scan import Scan, as_rng, assemble_scan, check_pose
from lidar_sim.scene import GROUND_CATEGORIES, REFLECTANCE, Actor, Scene
from lidar_sim.shapes import shape_template
from lidar_sim.spec import LidarSpec


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _rz(yaw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros(np.shape(yaw) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def cast_scan_rolling(
    scene_t: Scene,
    scene_t1: Scene,
    spec: LidarSpec,
    sensor_pose_t: np.ndarray,
    sensor_pose_t1: np.ndarray,
    rng: np.random.Generator | int | None,
    exclude_ids: Iterable[int] = (),
    dt: float | None = None,
) -> Scan:
    """Cast a motion-distorted revolution (see the module docstring).

    Args:
        scene_t, scene_t1: states at the reference time and ``dt`` later (actors matched
            by id; actors missing from ``scene_t1`` stay still during the sweep).
            Ground and structures come from ``scene_t``.
        spec: the sensor.
        sensor_pose_t, sensor_pose_t1: ``(4, 4)`` world-from-sensor poses at the two times.
        rng, exclude_ids: as for :func:`lidar_sim.cast_scan`.
        dt: time between the two states [s]; default one sensor period.

    Returns:
        A scan with ``points`` in the firing-time sensor frames and ``deskewed`` set.
    """
    if getattr(scene_t, "terrain", None) is not None:
        raise LidarSimError("cast_scan_rolling casts the flat ground only; the scene has a "
                            "terrain (use cast_scan, or terrain=None)")
    for s in (scene_t, scene_t1):
        if not isinstance(s, Scene):
            raise LidarSimError(f"scenes must be lidar_sim.Scene, got {type(s).__name__}")
    if not isinstance(spec, LidarSpec):
        raise LidarSimError(f"spec must be a lidar_sim.LidarSpec, got {type(spec).__name__}")
    pose0 = check_pose(sensor_pose_t, "sensor_pose_t")
    pose1 = check_pose(sensor_pose_t1, "sensor_pose_t1")
    dt = spec.period if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise LidarSimError(f"dt must be > 0, got {dt}")
    gen = as_rng(rng)
    rays = ray_arrays(spec)
    n_beams, n_steps = spec.n_beams, spec.azimuth_steps
    frac = spec.time_offsets() / dt  # (A,) fraction of the motion at each firing step
    r0, o0 = pose0[:3, :3], pose0[:3, 3]

    # Sensor at each step, in the reference sensor frame: x_ref = R_s x_tau + t_s.
    rel = np.linalg.solve(pose0, pose1)
    rotvec = Rotation.from_matrix(rel[:3, :3]).as_rotvec()
    r_s = Rotation.from_rotvec(frac[:, None] * rotvec).as_matrix()  # (A, 3, 3)
    t_s = frac[:, None] * rel[:3, 3]  # (A, 3)
    dirs = rays.dirs.reshape(n_steps, n_beams, 3)
    d_ref = np.einsum("aij,abj->abi", r_s, dirs).reshape(-1, 3)  # (R, 3)
    o_ref = np.repeat(t_s, n_beams, axis=0)  # (R, 3)
    step_of_ray = rays.azimuth.astype(np.int64)

    n_rays = len(d_ref)
    best_t = np.full(n_rays, np.inf)
    cos_all = np.zeros(n_rays)
    geom_id = np.full(n_rays, -1, np.int32)
    if scene_t.ground_z is not None:
        n_g = r0[2]  # world +z in the reference sensor frame
        cos_g = d_ref @ n_g
        with np.errstate(divide="ignore", invalid="ignore"):
            t_g = (scene_t.ground_z - o0[2] - o_ref @ n_g) / cos_g
        ok = (t_g > 0) & (t_g <= spec.max_range)
        best_t[ok], cos_all[ok] = t_g[ok], cos_g[ok]

    excluded = {int(i) for i in exclude_ids}
    actors = [a for a in scene_t.actors if a.actor_id not in excluded]
    inside = containing(actors, o0)
    reach = spec.max_range + float(np.linalg.norm(pose1[:3, 3] - o0)) * np.abs(frac).max()
    geoms: list[Actor] = reachable(actors, o0, reach + 50.0)
    # Box centre (world axes, relative to o0) and yaw of every actor at every step.
    centres = np.zeros((len(geoms), n_steps, 3))
    yaws = np.zeros((len(geoms), n_steps))
    for k, a in enumerate(geoms):
        a1 = scene_t1.get(a.actor_id) or a
        centres[k] = (a.box[:3] - o0) + frac[:, None] * (a1.box[:3] - a.box[:3])
        yaws[k] = a.box[6] + frac * _wrap(a1.box[6] - a.box[6])
    structs = reachable(scene_t.structures, o0, reach)
    n_act = len(geoms)

    if structs:
        verts, faces = meshes_in_frame(structs, o0, r0)
        offsets = np.cumsum([0] + [len(f) for f in faces])
        tris = np.concatenate([v[f] for v, f in zip(verts, faces, strict=True)])
        flat = np.arange(len(tris) * 3, dtype=np.int32).reshape(-1, 3)
        tmax = np.minimum(best_t, spec.max_range)
        hit, t, cos, prim = first_hits(tris.reshape(-1, 3), flat, o_ref, d_ref, tmax)
        keep = t < best_t[hit]
        closer = np.flatnonzero(hit)[keep]
        best_t[closer], cos_all[closer] = t[keep], cos[keep]
        geom_id[closer] = n_act + np.searchsorted(offsets, prim[keep], side="right") - 1

    beam_az = spec.azimuths_rad()
    pos_s_world = t_s @ r0.T  # sensor position at each step, world axes rel. to o0
    for k, a in enumerate(geoms):
        centre, yaw = centres[k], yaws[k]
        # Firing steps whose beams can reach the actor's bounding sphere.
        rel_c = np.einsum("aji,aj->ai", r_s, (centre - pos_s_world) @ r0)  # sensor@tau
        dist = np.linalg.norm(rel_c, axis=1)
        radius = 0.5 * np.linalg.norm(a.box[3:6])
        half = np.arcsin(np.clip(radius / np.maximum(dist, 1e-9), 0, 1))
        gap = np.abs(_wrap(np.arctan2(rel_c[:, 1], rel_c[:, 0]) - beam_az))
        steps = np.flatnonzero(
            ((gap <= half + 2 * np.pi / n_steps) | (dist <= radius))
            & (dist - radius <= spec.max_range)
        )
        if len(steps) == 0:
            continue
        ray = (steps[:, None] * n_beams + np.arange(n_beams)).ravel()
        st = step_of_ray[ray]
        # Ray in the actor's box frame at its firing time.
        rot_box = np.einsum("ij,ajk->aik", r0.T, _rz(yaw))  # box axes in the ref frame
        o_loc = np.einsum("aji,aj->ai", rot_box[st], o_ref[ray] - centre[st] @ r0)
        d_loc = np.einsum("aji,aj->ai", rot_box[st], d_ref[ray])
        v_unit, faces = shape_template(a.shape)
        tmax = np.minimum(best_t[ray], spec.max_range)
        hit, t, cos, _ = first_hits(v_unit * a.box[3:6], faces, o_loc, d_loc, tmax)
        keep = t < best_t[ray][hit]
        closer = ray[hit][keep]
        best_t[closer], cos_all[closer] = t[keep], cos[keep]
        geom_id[closer] = k

    returned = np.isfinite(best_t) & (best_t <= spec.max_range)
    refl = np.array([a.material_reflectance for a in geoms + structs] + [REFLECTANCE["Ground"]])
    label_of = np.array([a.actor_id for a in geoms] + [-1] * (len(structs) + 1), np.int32)

    def deskew(idx: np.ndarray, rng_m: np.ndarray, g: np.ndarray) -> np.ndarray:
        x_ref = o_ref[idx] + d_ref[idx] * rng_m[:, None]
        on = np.flatnonzero((g >= 0) & (g < n_act))
        if len(on):
            k, st = g[on], step_of_ray[idx[on]]
            box0 = np.stack([a.box for a in geoms])[k]
            w = x_ref[on] @ r0.T - centres[k, st]  # world axes, from the box centre at tau
            w = np.einsum("aij,aj->ai", _rz(box0[:, 6] - yaws[k, st]), w) + (box0[:, :3] - o0)
            x_ref[on] = w @ r0
        return x_ref

    ground_of = np.array([False] * len(geoms)
                         + [a.category in GROUND_CATEGORIES for a in structs] + [True])
    return assemble_scan(spec, gen, returned, best_t, cos_all, geom_id, refl, label_of,
                         inside, deskew, ground_of=ground_of)  # fmt: skip
