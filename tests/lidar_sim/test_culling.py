"""The fast paths of cast_scan give the same scan as the plain ones.

Actors and structures are cast only on the rays that can reach them (angular bounds,
``rays.actor_rays`` and ``static.static_rays``), and a rough terrain is walked over its
lattice (``terrain_cast``) instead of being cast as triangles: each is checked against the
plain method (every ray cast; the lattice's triangles cast with Embree directly). The
sensor-in-an-actor test prefilters by bounding spheres, the level ground is hit in one
compiled pass, and the return model decides most draws without float32 ``expm1``: each is
checked against the plain formulation.
"""

import numpy as np
import pytest
from embreex import mesh_construction, rtcore_scene
from numba import njit
from scipy.spatial.transform import Rotation

import lidar_sim.raycast as raycast
import lidar_sim.static as static
from lidar_sim import Actor, Scene, Terrain, cast_scan, get_lidar_spec
from lidar_sim.meshes import containing, meshes_in_frame, reachable
from lidar_sim.rays import actor_rays, plane_ground
from lidar_sim.returns import _draw_return
from lidar_sim.scene import box_to_world, world_to_box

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



def test_containing_matches_the_box_test_of_every_actor():
    rng = np.random.default_rng(11)
    actors = _items(rng, 80, 6.0, ["box", "car"])
    points = [rng.uniform(-45, 45, 3) for _ in range(200)]
    for a in actors[:40]:  # points inside, on faces, edges and corners, just outside
        half = a.box[3:6] / 2
        for local in (rng.uniform(-1, 1, 3) * half, half, -half, [half[0], 0.0, 0.0],
                      half * (1 + 1e-12), rng.uniform(-1, 1, 3) * half * 1.01):
            points.append(box_to_world(a.box, np.asarray(local, float)[None])[0])
    found = 0
    for p in points:
        plain = tuple(a.actor_id for a in actors
                      if np.all(np.abs(world_to_box(a.box, p[None])[0]) <= a.box[3:6] / 2))
        assert containing(actors, p) == plain
        found += bool(plain)
    assert found > 100 and containing([], points[0]) == ()


@pytest.mark.parametrize("num", [-1.73, 0.0, 2.5])
def test_plane_ground_matches_the_column_expression(num):
    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(5000, 3))
    dirs[:100, 2] = 0.0  # parallel to a level ground: +-inf, or NaN when num is 0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    cx, cy, cz = (np.ascontiguousarray(dirs[:, k]) for k in range(3))
    for n_g in (np.array([0.0, 0.0, 1.0]), Rotation.from_rotvec([0.1, -0.05, 0.3]).apply(
            [0.02, -0.01, 1.0] / np.linalg.norm([0.02, -0.01, 1.0]))):
        cos = cx * n_g[0] + cy * n_g[1] + cz * n_g[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / cos
        hit = (t > 0) & (t <= 120.0)
        tmax = np.where(hit, t, 120.0).astype(np.float32)
        out = np.empty(5000), np.empty(5000), np.empty(5000, bool), np.empty(5000, np.float32)
        plane_ground(cx, cy, cz, n_g, num, 120.0, *out)
        for got, want in zip(out, (t, cos, hit, tmax), strict=True):
            np.testing.assert_array_equal(got, want)


@njit
def _plain_return(u, power, dark32):
    p_return = -np.expm1(-power)
    return u < p_return, u < p_return * dark32


@njit
def _decisions(u, power, dark32):
    out = np.empty((len(u), 4), np.bool_)
    for k in range(len(u)):
        out[k, 0], out[k, 1] = _draw_return(u[k], power[k], dark32)
        out[k, 2], out[k, 3] = _plain_return(u[k], power[k], dark32)
    return out


@pytest.mark.parametrize("dark", [0.0, 0.23, 1.0])
def test_draw_return_decides_as_the_float32_probability(dark):
    rng = np.random.default_rng(2)
    power = np.concatenate([10.0 ** rng.uniform(-12, 2, 20000), [0.0, 1e-40, 1e-30, 40.0]])
    power = power.astype(np.float32)
    p = -np.expm1(-power)  # numpy's float32 expm1: the draws next to the thresholds
    dark32 = np.float32(dark)
    near = np.concatenate([p, np.nextafter(p, 0), np.nextafter(p, 1), p * dark32,
                           np.nextafter(p * dark32, 0), np.nextafter(p * dark32, 1)])
    u = np.concatenate([rng.random(len(power)).astype(np.float32), near.astype(np.float32)])
    out = _decisions(u, np.tile(power, len(u) // len(power)), dark32)
    returned = out[:, 2]
    assert returned.any() and not returned.all()
    np.testing.assert_array_equal(out[:, 0], out[:, 2])  # returned
    np.testing.assert_array_equal(out[returned, 1], out[returned, 3])  # dark, if returned
