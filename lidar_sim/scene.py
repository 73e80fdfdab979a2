"""Scenes of rigid actors: boxes in the world frame (right-handed, z up), shapes, structures."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lidar_sim.errors import LidarSimError
from lidar_sim.shapes import shape_names, shape_template
from lidar_sim.terrain import Terrain

# Material reflectance in [0, 1] per category (used by the intensity model, see raycast).
REFLECTANCE: dict[str, float] = {
    "Car": 0.6, "Van": 0.6, "Truck": 0.5, "Pedestrian": 0.4, "Cyclist": 0.5,
    "Barrier": 0.8, "Ground": 0.15, "Sidewalk": 0.5, "Vegetation": 0.6, "Pole": 0.5,
    "Sign": 0.9, "Trunk": 0.4,
}  # fmt: skip
DEFAULT_REFLECTANCE = 0.5
# Structure categories whose points are labelled ground (their surface is walkable ground).
GROUND_CATEGORIES = frozenset({"Sidewalk", "Curb"})


@dataclass(frozen=True, eq=False)  # identity equality: boxes are arrays
class Actor:
    """A rigid object.

    Attributes:
        actor_id: stable integer id; it is the per-point instance label (must be >= 0
            for scene actors; ignored for structures, which are labelled -1).
        category: KITTI category name ("Car", "Truck", ...), or e.g. "Barrier".
        box: ``[x, y, z, l, w, h, yaw]`` in the world frame, (x, y, z) the box centre
            (z = h / 2 for an object on a z = 0 ground), yaw about +z from +x, CCW.
        shape: mesh drawn inside the box: "box" (the box itself), "car", "truck", ...
            (``lidar_sim.SHAPES``), or a mesh file's shape (``lidar_sim.load_shape``).
        reflectance: material reflectance in [0, 1]; None takes the category default.
    """

    actor_id: int
    category: str
    box: np.ndarray
    shape: str = "box"
    reflectance: float | None = None

    def __post_init__(self) -> None:
        try:
            aid = int(self.actor_id)
        except (TypeError, ValueError):
            raise LidarSimError(f"actor id {self.actor_id!r} is not an integer") from None
        object.__setattr__(self, "actor_id", aid)
        try:
            box = np.array(self.box, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise LidarSimError(f"actor {aid}: box is not numeric: {self.box!r}") from None
        if box.shape != (7,):
            raise LidarSimError(
                f"actor {aid}: box needs 7 values [x,y,z,l,w,h,yaw], got {box.size}"
            )
        if not np.isfinite(box).all():  # array methods: ~2x cheaper than np.all/np.any
            raise LidarSimError(f"actor {aid}: box has non-finite values {box.tolist()}")
        if (box[3:6] <= 0).any():
            raise LidarSimError(
                f"actor {aid}: box sizes l, w, h must be > 0, got {box[3:6].tolist()}"
            )
        box.setflags(write=False)
        object.__setattr__(self, "box", box)
        if self.shape not in shape_names():
            raise LidarSimError(f"actor {aid}: unknown shape {self.shape!r}; choose one of: "
                                f"{', '.join(shape_names())}")
        if self.reflectance is not None and not (0.0 <= float(self.reflectance) <= 1.0):
            raise LidarSimError(f"actor {aid}: reflectance must be in [0, 1]")

    @property
    def material_reflectance(self) -> float:
        """The reflectance used for intensities."""
        if self.reflectance is not None:
            return float(self.reflectance)
        return REFLECTANCE.get(self.category, DEFAULT_REFLECTANCE)

    def vertices_world(self) -> np.ndarray:
        """Mesh vertices in the world frame, ``(V, 3)`` float64."""
        v_unit, _ = shape_template(self.shape)
        return box_to_world(self.box, v_unit * self.box[3:6])

    @property
    def faces(self) -> np.ndarray:
        """Mesh triangles ``(F, 3)`` int32 indexing ``vertices_world()``."""
        return shape_template(self.shape)[1]


def box_to_world(box: np.ndarray, points_box: np.ndarray) -> np.ndarray:
    """Map points from a box's local frame (centre origin, x along heading) to the world."""
    c, s = np.cos(box[6]), np.sin(box[6])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return points_box @ rot.T + box[:3]


def world_to_box(box: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Map world points into a box's local frame (inverse of :func:`box_to_world`)."""
    c, s = np.cos(box[6]), np.sin(box[6])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (points_world - box[:3]) @ rot


@dataclass(frozen=True, eq=False)
class Scene:
    """One state of the world.

    Attributes:
        actors: labelled rigid actors (unique ``actor_id`` >= 0).
        ground_z: height of the flat ground plane (analytic, infinite); None for none.
        structures: static actors (guard rails, barriers); their points get instance -1,
            ground False (True for categories in :data:`GROUND_CATEGORIES`, e.g. raised
            sidewalks), and move by ego motion only in the scene flow.
        terrain: slope and roughness of the ground (:class:`lidar_sim.terrain.Terrain`);
            None: the flat plane ``z = ground_z``.
    """

    actors: Sequence[Actor] = ()
    ground_z: float | None = 0.0
    structures: Sequence[Actor] = ()
    terrain: Terrain | None = None
    _index: dict[int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        actors = tuple(self.actors)
        structures = tuple(self.structures)
        for a in actors + structures:
            if not isinstance(a, Actor):
                raise LidarSimError(
                    f"scene entries must be lidar_sim.Actor, got {type(a).__name__}"
                )
        ids = [a.actor_id for a in actors]
        bad = [i for i in ids if i < 0]
        if bad:
            raise LidarSimError(f"actor ids must be >= 0 (-1 means background), got {bad}")
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise LidarSimError(f"duplicate actor ids in scene: {dup}")
        if self.ground_z is not None:
            gz = float(self.ground_z)
            if not np.isfinite(gz):
                raise LidarSimError(f"ground_z must be finite or None, got {self.ground_z}")
            object.__setattr__(self, "ground_z", gz)
        if self.terrain is not None and not isinstance(self.terrain, Terrain):
            raise LidarSimError(f"terrain must be a lidar_sim.Terrain, got "
                                f"{type(self.terrain).__name__}")
        object.__setattr__(self, "actors", actors)
        object.__setattr__(self, "structures", structures)
        object.__setattr__(self, "_index", {i: k for k, i in enumerate(ids)})

    @property
    def actor_ids(self) -> np.ndarray:
        """Ids of the actors, ``(M,)`` int64, in scene order."""
        return np.array([a.actor_id for a in self.actors], dtype=np.int64)

    @property
    def boxes_world(self) -> np.ndarray:
        """Actor boxes ``(M, 7)`` float64, world frame, in scene order."""
        if not self.actors:
            return np.zeros((0, 7))
        return np.stack([a.box for a in self.actors])

    def get(self, actor_id: int) -> Actor | None:
        """The actor with this id, or None."""
        k = self._index.get(int(actor_id))
        return None if k is None else self.actors[k]


def barrier_segments(
    polyline_xy_world: np.ndarray,
    *,
    height: float = 0.8,
    thickness: float = 0.3,
    ground_z: float = 0.0,
    max_length: float = 25.0,
    category: str = "Barrier",
    first_id: int = 0,
) -> tuple[Actor, ...]:
    """Static barrier boxes along a road edge, for ``Scene(structures=...)``.

    The polyline is split into pieces of at most ``max_length`` metres (long boxes far
    from the sensor lose float32 precision in Embree and defeat range culling); each
    piece is a box of the given height and thickness standing on ``ground_z``, centred
    on the polyline.

    Args:
        polyline_xy_world: ``(K, 2)`` vertices of the edge (K >= 2), world frame.
        height, thickness, ground_z, max_length: metres.
        category: category name (sets the default reflectance).
        first_id: id of the first box (structure ids are not labels).

    Returns:
        The barrier boxes as actors.
    """
    pts = np.asarray(polyline_xy_world, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise LidarSimError("barrier polyline must be a finite (K, 2) array with K >= 2")
    if not (height > 0 and thickness > 0 and max_length > 0):
        raise LidarSimError("barrier height, thickness and max_length must be > 0")
    out: list[Actor] = []
    for p0, p1 in zip(pts[:-1], pts[1:], strict=True):
        seg = p1 - p0
        length = float(np.hypot(*seg))
        if length == 0.0:
            continue
        n = int(np.ceil(length / max_length))
        yaw = float(np.arctan2(seg[1], seg[0]))
        for k in range(n):
            mid = p0 + seg * (k + 0.5) / n
            box = [mid[0], mid[1], ground_z + height / 2, length / n, thickness, height, yaw]
            out.append(Actor(first_id + len(out), category, np.array(box)))
    return tuple(out)
