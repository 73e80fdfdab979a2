"""Actor meshes moved into a casting frame, their triangle planes, and Embree scenes of them.

Embree is float32: geometry is moved into a frame near the sensor (the sensor frame for
moving actors, a nearby anchor for cached structures) before it is handed over, and
each hit's range is recomputed in float64 from the triangle planes given here.

Every Embree scene (each with its own Embree device) is made by :func:`embree_scene`,
which refuses to work in a process forked from one that had already made one: Embree's
task scheduler (oneTBB) is process-wide and does not survive ``fork`` — the child
inherits its state without its worker threads and can hang in its first BVH build. A
clear error replaces that hang; ``spawn`` and ``forkserver`` workers start clean.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from embreex import mesh_construction, rtcore_scene

from lidar_sim.errors import LidarSimError
from lidar_sim.scene import Actor, world_to_box
from lidar_sim.shapes import shape_template
from lidar_sim.transforms import apply_rigid

_embree: dict[str, int | None] = {
    "used_by": None,  # pid of this process once it has made an Embree scene
    "forked_from": None,  # pid of the Embree-using parent this process was forked from
}


def _after_fork_in_child() -> None:
    if _embree["used_by"] is not None:
        _embree["forked_from"] = _embree["used_by"]


os.register_at_fork(after_in_child=_after_fork_in_child)


def embree_scene() -> rtcore_scene.EmbreeScene:
    """A new, empty Embree scene; a :class:`LidarSimError` in a process forked from one
    that had already made an Embree scene (its thread pool can hang the child)."""
    if _embree["forked_from"] is not None:
        raise LidarSimError(
            f"lidar_sim: process {os.getpid()} was forked from process "
            f"{_embree['forked_from']}, which had already ray-cast with Embree, whose thread "
            "pool does not survive fork (a cast here can hang); start worker processes "
            "with 'spawn' or 'forkserver' (e.g. AsyncVectorEnv(..., context='spawn'))")
    _embree["used_by"] = os.getpid()
    return rtcore_scene.EmbreeScene()


def reachable(actors: Sequence[Actor], origin: np.ndarray, max_range: float) -> list[Actor]:
    """Actors whose bounding sphere comes within ``max_range`` of ``origin``."""
    if not actors:
        return []
    boxes = np.stack([a.box for a in actors])
    gap = np.linalg.norm(boxes[:, :3] - origin, axis=1) - 0.5 * np.linalg.norm(
        boxes[:, 3:6], axis=1
    )
    return [actors[i] for i in np.flatnonzero(gap <= max_range)]


def containing(actors: Sequence[Actor], point_world: np.ndarray) -> tuple[int, ...]:
    """Ids of the actors whose box contains ``point_world`` (faces included).

    Only the actors whose bounding sphere (grown by a relative 1e-9 and 1e-9 m, far more
    than the rounding of either test) holds the point get the exact box test: a scan has
    ~10^2 actors and the sensor is inside almost none, so one vectorised distance test
    replaces ~10^2 per-actor transforms."""
    if not actors:
        return ()
    boxes = np.stack([a.box for a in actors])
    gap = np.linalg.norm(boxes[:, :3] - point_world, axis=1) - 0.5 * np.linalg.norm(
        boxes[:, 3:6], axis=1) * (1.0 + 1e-9)
    return tuple(
        actors[i].actor_id for i in np.flatnonzero(gap <= 1e-9)
        if np.all(np.abs(world_to_box(actors[i].box, point_world[None])[0])
                  <= actors[i].box[3:6] / 2)
    )  # fmt: skip


def meshes_in_frame(geoms: Sequence[Actor], origin: np.ndarray, rot: np.ndarray):
    """Vertices of every actor's mesh in the frame at ``origin`` with world-from-frame
    rotation ``rot`` (list of ``(V, 3)`` float64: ``R^T (v - origin)``), and their faces."""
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
        framed = apply_rigid(rot.T, -(rot.T @ origin), world.reshape(-1, 3))  # R^T (v - o)
        framed = framed.reshape(world.shape)
        for k, i in enumerate(members):
            verts[i] = framed[k]
    return verts, [a.faces for a in geoms]


def triangle_planes(verts: Sequence[np.ndarray], faces: Sequence[np.ndarray]):
    """Planes ``n . p = d`` of all triangles of the meshes, in mesh order: unit normals
    ``(T, 3)`` and offsets ``(T,)`` (float64, the meshes' frame)."""
    tris = np.concatenate([v[f] for v, f in zip(verts, faces, strict=True)])  # (T, 3, 3)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, tris[:, 0])


def merged_mesh(verts: Sequence[np.ndarray], faces: Sequence[np.ndarray]):
    """One Embree scene holding the given meshes as a single geometry, and the mesh index of
    each of its triangles (``(T,)`` int32, triangles in mesh order): with one geometry a
    hit's ``primID`` alone names the triangle, so the cheapest query suffices."""
    base = np.cumsum([0] + [len(v) for v in verts[:-1]])
    v_all = np.concatenate(verts).astype(np.float32)
    f_all = np.concatenate([f + b for f, b in zip(faces, base, strict=True)]).astype(np.int32)
    e_scene = embree_scene()
    mesh_construction.TriangleMesh(e_scene, v_all, f_all)
    owner = np.repeat(np.arange(len(faces), dtype=np.int32), [len(f) for f in faces])
    return e_scene, owner
