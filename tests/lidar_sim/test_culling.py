"""The fast paths of cast_scan give the same scan as the plain ones.

Actors and structures are cast only on the rays that can reach them (angular bounds,
``rays.actor_rays`` and ``static.static_rays``), and a rough terrain is walked over its
lattice (``terrain_cast``) instead of being cast as triangles: each is checked against the
plain method (every ray cast; the lattice's triangles cast with Embree directly).
"""

import numpy as np
import pytest
from embreex import mesh_construction, rtcore_scene
from scipy.spatial.transform import Rotation

import lidar_sim.raycast as raycast
import lidar_sim.static as static
from lidar_sim import Actor, Scene, Terrain, cast_scan, get_lidar_spec
from lidar_sim.meshes import meshes_in_frame, reachable
from lidar_sim.rays import actor_rays

SPEC = get_lidar_spec("hdl64e")
FIELDS = ("points", "instance", "ground", "ring", "azimuth_index", "range")


def _tilted_pose(rng, z=1.73):
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(rng.uniform(-0.15, 0.15, 3)).as_matrix()
    pose[:3, 3] = [rng.uniform(-5, 5), rng.uniform(-5, 5), z]
    return pose


def _items(rng, n, size_hi, shapes):
    out = []
    for i in range(n):
        x, y = rng.uniform(-40, 40, 2)
        lwh = rng.uniform(0.1, size_hi, 3)
        out.append(Actor(i + 1, "Car", [x, y, rng.uniform(-1, 4), *lwh, rng.uniform(-3, 3)],
                         str(rng.choice(shapes))))
    return out


def _same(scene, pose, monkeypatch, module, name, everything):
    fast = cast_scan(scene, SPEC, pose, 3)
    with monkeypatch.context() as m:
        m.setattr(module, name, everything)
        plain = cast_scan(scene, SPEC, pose, 3)
    assert len(fast) > 1000
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(fast, f), getattr(plain, f), err_msg=f)


@pytest.mark.parametrize("seed", range(6))
def test_actor_culling_gives_the_same_scan(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    actors = [a for a in _items(rng, 40, 6.0, ["box", "car", "truck", "pedestrian"])
              if np.hypot(*a.box[:2]) > 8]  # the sensor stays outside every actor
    scene = Scene(actors, 0.0)
    pose = _tilted_pose(rng)
    rays = actor_rays(SPEC, meshes_in_frame(
        reachable(actors, pose[:3, 3], SPEC.max_range), pose[:3, 3], pose[:3, :3])[0])
    assert rays is not None and len(rays) < SPEC.n_rays  # it does cull
    _same(scene, pose, monkeypatch, raycast, "actor_rays", lambda *a: None)


@pytest.mark.parametrize("seed", range(6))
def test_structure_culling_gives_the_same_scan(seed, monkeypatch):
    rng = np.random.default_rng(100 + seed)
    structures = []
    for a in _items(rng, 60, 9.0, ["box", "foliage", "sign"]):
        box = a.box.copy()
        box[3] = rng.uniform(0.1, 30.0)  # long walls and rails too
        structures.append(Actor(0, "Barrier", box, a.shape))
    terrain = Terrain(0.0, 0.0, 0.03, 1.0, seed, undulation_sd=0.1) if seed % 2 else None
    scene = Scene([], 0.0 if seed % 3 else None, tuple(structures), terrain)
    _same(scene, _tilted_pose(rng, rng.uniform(0.5, 3.0)), monkeypatch, static, "static_rays",
          lambda *a: np.arange(len(a[-1])))


def _lattice_embree(terrain, pose, dirs, reach=90.0):
    """First hits of ``dirs`` (world) from the pose on the terrain's lattice triangles, cast
    with Embree in a frame centred on the sensor (an independent route to the same surface)."""
    o = pose[:3, 3]
    c = terrain.cell
    i0, j0 = np.floor((o[:2] - reach) / c).astype(int)
    n = int(2 * reach / c) + 2
    ii, jj = np.meshgrid(np.arange(i0, i0 + n + 1), np.arange(j0, j0 + n + 1), indexing="ij")
    xy = np.stack([ii.ravel() * c, jj.ravel() * c], 1)
    verts = np.column_stack([xy - o[:2], terrain.height(xy) - o[2]])
    ci, cj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v00 = (ci * (n + 1) + cj).ravel()
    faces = np.concatenate([np.stack([v00, v00 + n + 1, v00 + 1], 1),
                            np.stack([v00 + n + 2, v00 + 1, v00 + n + 1], 1)])
    scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(scene, verts.astype(np.float32), faces.astype(np.int32))
    res = scene.run(np.zeros((len(dirs), 3), np.float32), dirs.astype(np.float32),
                    dists=np.full(len(dirs), 80.0, np.float32), output=1)
    tri = verts[faces[res["primID"]]]  # exact range from the hit triangle's plane
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    t = np.einsum("ij,ij->i", nrm, tri[:, 0]) / np.einsum("ij,ij->i", nrm, dirs)
    return np.where(res["geomID"] >= 0, t, np.inf)


@pytest.mark.parametrize("terrain, aligned", [
    (Terrain(0.0, 0.0, 0.05, 1.0, 3, undulation_sd=0.15), False),
    (Terrain(0.01, -0.02, 0.03, 0.7, 8, undulation_sd=0.1), False),
    (Terrain(0.0, 0.0, 0.03, 1.0, 3, undulation_sd=0.08), True),  # rays along lattice lines
])
def test_lattice_walk_matches_embree_on_the_lattice_triangles(terrain, aligned):
    rng = np.random.default_rng(7)
    x, y = (5007.5, 6.0) if aligned else (3012.5, -771.2)
    pose = np.eye(4) if aligned else _tilted_pose(rng, 1.73)
    pose[:2, 3] = [x, y]
    pose[2, 3] = 1.73 if aligned else pose[2, 3]
    pose[2, 3] += terrain.height(np.array([[x, y]]))[0]
    scan = cast_scan(Scene([], 0.0, terrain=terrain), SPEC.noiseless(), pose, 0)
    dirs = SPEC.ray_directions() @ pose[:3, :3].T
    t_ref = _lattice_embree(terrain, pose, dirs)
    ray = scan.azimuth_index.astype(np.int64) * SPEC.n_beams + scan.ring
    assert len(scan) > 80_000 and scan.ground.all()
    assert np.abs(scan.range - t_ref[ray]).max() < 1e-4  # same first hits
    missed = np.ones(SPEC.n_rays, bool)
    missed[ray] = False
    assert not (t_ref[missed] <= SPEC.max_range).any()  # and no hit was left out
