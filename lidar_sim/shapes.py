"""Low-poly actor meshes in unit-box coordinates.

Every template lies inside the unit box ``[-0.5, 0.5]^3`` (x along the heading, z up) and
is scaled by the actor's (l, w, h), so the actor's box stays a valid (tight for "box")
label for whatever shape is drawn. The built-in templates are unions of convex pieces,
each triangulated by its convex hull (scipy's Qhull); triangle winding is not used
anywhere. A user's own mesh file (``.obj``, ``.glb``, ``.ply``, ``.stl``: whatever trimesh
reads) becomes a shape with :func:`load_shape`, its bounds stretched onto the unit box.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from lidar_sim.errors import LidarSimError


def _prism(profile_xz: list[tuple[float, float]], half_w: float) -> np.ndarray:
    """Points of a convex side profile (x, z) extruded over y in [-half_w, half_w]."""
    pts = [(x, y, z) for x, z in profile_xz for y in (-half_w, half_w)]
    return np.asarray(pts, dtype=np.float64)


def _frustum(x_bottom, x_top, z_bottom, z_top, half_w_bottom, half_w_top) -> np.ndarray:
    """Points of a cabin: a box whose top face is shorter and narrower than its bottom."""
    pts = [(x, y, z_bottom) for x in x_bottom for y in (-half_w_bottom, half_w_bottom)]
    pts += [(x, y, z_top) for x in x_top for y in (-half_w_top, half_w_top)]
    return np.asarray(pts, dtype=np.float64)


def _box_points(x0, x1, y0, y1, z0, z1) -> np.ndarray:
    return np.asarray([(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], float)


def _octagon(radius, z0, z1, x_centre=0.0, x_half=None) -> np.ndarray:
    """Points of a vertical octagonal prism (x half-size ``x_half``, y half-size ``radius``)."""
    ang = np.arange(8) * np.pi / 4
    xh = radius if x_half is None else x_half
    ring = np.stack([x_centre + xh * np.cos(ang), radius * np.sin(ang)], axis=1)
    return np.asarray([(x, y, z) for x, y in ring for z in (z0, z1)], dtype=np.float64)


def _foliage(n: int = 18, side: float = 0.2, seed: int = 19) -> list[np.ndarray]:
    """A porous crown: ``n`` small cubes scattered in the ellipsoid inscribed in the unit
    box (a fixed draw), plus one cube against the middle of each face so the shape touches
    all six. Rays pass through the gaps: a tree or hedge returns only part of its rays."""
    rng = np.random.default_rng(seed)
    h = side / 2
    centres = []
    while len(centres) < n:
        c = rng.uniform(-0.5 + h, 0.5 - h, 3)
        if np.sum((c / (0.5 - h)) ** 2) <= 1.0:
            centres.append(c)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            c = np.zeros(3)
            c[axis] = sign * (0.5 - h)
            centres.append(c)
    # each piece a tetrahedron on alternate corners of its cube (4 triangles, not 12): seen
    # along an axis it covers the cube's square, so the crown's porosity stays about the same
    pieces = [_box_points(*(v for k in range(3) for v in (c[k] - h, c[k] + h))) for c in centres]
    return [p[[0, 3, 5, 6]] for p in pieces]


# Convex pieces (point sets) per shape, unit-box coordinates.
_PIECES: dict[str, list[np.ndarray]] = {
    "box": [_box_points(-0.5, 0.5, -0.5, 0.5, -0.5, 0.5)],
    # Sedan: chamfered lower body (60% of the height) plus a tapered cabin on top.
    "car": [
        _prism(
            [(-0.5, -0.5), (0.5, -0.5), (0.5, -0.05), (0.42, 0.1), (-0.46, 0.1), (-0.5, 0.0)], 0.5
        ),
        _frustum((-0.38, 0.22), (-0.3, 0.02), 0.1, 0.5, 0.46, 0.38),
    ],
    # Truck: a cab at the front (75% of the height) and a full-height cargo box behind it.
    "truck": [
        _prism([(0.3, -0.5), (0.5, -0.5), (0.5, 0.08), (0.44, 0.25), (0.3, 0.25)], 0.48),
        _box_points(-0.5, 0.27, -0.5, 0.5, -0.5, 0.5),
    ],
    # Van: one tall body with a sloped windscreen.
    "van": [_prism([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.0), (0.3, 0.5), (-0.5, 0.5)], 0.5)],
    # Pedestrian: an octagonal body and a smaller head.
    "pedestrian": [_octagon(0.5, -0.5, 0.33), _octagon(0.3, 0.33, 0.5)],
    # Cyclist: a thin bicycle along the heading and an octagonal rider over it.
    "cyclist": [
        _box_points(-0.5, 0.5, -0.12, 0.12, -0.5, 0.0),
        _octagon(0.5, -0.1, 0.5, x_centre=-0.1, x_half=0.2),
    ],
    # Vegetation (tree crown, hedge): porous, see _foliage.
    "foliage": _foliage(),
    # Traffic sign: a thin post through the box's middle and a plate at the top.
    "sign": [
        _box_points(-0.5, 0.5, -0.06, 0.06, -0.5, 0.5),
        _box_points(-0.5, 0.5, -0.5, 0.5, 0.2, 0.5),
    ],
}  # fmt: skip

SHAPES: tuple[str, ...] = tuple(_PIECES)  # the built-in shapes
_LOADED: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # shapes from mesh files


def shape_names() -> tuple[str, ...]:
    """Every shape an actor may name: the built-in ones, then those loaded from files."""
    return SHAPES + tuple(_LOADED)


def shape_template(shape: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` float64 (unit-box coordinates) and faces ``(F, 3)`` int32 of a shape.

    Raises:
        LidarSimError: for an unknown shape name.
    """
    loaded = _LOADED.get(shape)
    return _builtin_template(shape) if loaded is None else loaded


def load_shape(path: str | Path, name: str | None = None, *, y_up: bool = False) -> str:
    """Make the mesh in a file an actor shape (``Actor(..., shape=name)``) and return its name.

    The mesh (all its parts, read with trimesh) is stretched so that its axis-aligned
    bounds fill the unit box: an actor drawn with it fills its (l, w, h) box exactly, as
    the built-in "box" does. The file's axes are x forward, y left, z up, or with
    ``y_up`` glTF's (z forward, x left, y up). Loading the same mesh under the same name
    again is a no-op.

    Args:
        path: the mesh file.
        name: the shape's name (default: the file's stem); not a built-in name.
        y_up: the file uses glTF's axes.

    Raises:
        LidarSimError: the file cannot be read as a mesh, has no triangle with area, is
            flat along an axis, or the name is taken (a built-in, or another mesh).
    """
    import trimesh  # only here: the built-in shapes need no file reader

    path = Path(path)
    name = path.stem if name is None else str(name)
    if name in SHAPES:
        raise LidarSimError(f"{path}: shape name {name!r} is a built-in shape; pass another name")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise LidarSimError(f"{path}: not a mesh trimesh can read ({exc})") from None
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), np.int64)
    if y_up:
        verts = verts[:, [2, 0, 1]]  # (x, y, z) = glTF's (z, x, y): a proper rotation
    v_unit, f = _unit_box_mesh(verts, faces, path)
    old = _LOADED.get(name)
    if old is not None and not (np.array_equal(old[0], v_unit) and np.array_equal(old[1], f)):
        raise LidarSimError(f"{path}: shape {name!r} is already loaded from another mesh")
    _LOADED[name] = (v_unit, f)
    return name


def _unit_box_mesh(verts: np.ndarray, faces: np.ndarray, path: Path):
    """A mesh's vertices stretched onto the unit box, and its faces with area (read-only)."""
    if len(faces) == 0 or not np.all(np.isfinite(verts)):
        raise LidarSimError(f"{path}: the mesh has no faces or non-finite vertices")
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    if np.any(hi - lo <= 0):
        raise LidarSimError(f"{path}: the mesh is flat along an axis (bounds {lo} .. {hi})")
    v = (verts - (lo + hi) / 2) / (hi - lo)
    tri = v[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = faces[area > 0].astype(np.int32)
    if len(f) == 0:
        raise LidarSimError(f"{path}: the mesh has no triangle with area")
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


@cache
def _builtin_template(shape: str) -> tuple[np.ndarray, np.ndarray]:
    if shape not in _PIECES:
        raise LidarSimError(
            f"unknown actor shape {shape!r}; choose one of: {', '.join(shape_names())}")
    verts, faces, base = [], [], 0
    for pts in _PIECES[shape]:
        hull = ConvexHull(pts)
        used = np.unique(hull.simplices)
        remap = np.full(len(pts), -1, np.int64)
        remap[used] = np.arange(len(used)) + base
        verts.append(pts[used])
        faces.append(remap[hull.simplices])
        base += len(used)
    v = np.concatenate(verts)
    f = np.concatenate(faces).astype(np.int32)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f
