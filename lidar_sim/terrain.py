"""Ground that is not a level plane: a world-anchored slope plus a rough heightfield.

The ground height at world ``(x, y)`` is ``ground_z + slope_x x + slope_y y + r(x, y)``.
``r`` is a triangulated heightfield on a world-anchored square lattice (spacing
``cell``): vertex ``(i, j)`` at ``(i cell, j cell)`` has height
``roughness_sd * T1[i, j] + undulation_sd * T2[i, j]``, with ``T1`` and ``T2`` smooth
periodic 256 x 256 random textures (unit sd, clipped to +/-3, fixed by ``seed``; ``T1``
smoothed over about 1 cell, ``T2`` over about 8: bumps and a long swell); each cell is
split along its ``u + v = 1`` diagonal into two planar triangles.

A **verge** (``verge_sd`` > 0 and a ``road``) adds ``verge_sd * T3 * ramp(d)`` to the
vertices: ``d`` is a vertex's distance from the road surface (``road``: lane segments
``(x0, y0, x1, y1, half_width)``, world), ``ramp`` rises smoothly from 0 at ``verge_from``
to 1 at ``verge_from + verge_ramp`` (a bank), and ``T3`` is a third texture smoothed over
about :data:`VERGE_SMOOTH` cells and clipped at +/- :data:`VERGE_CLIP`: lawns, front
gardens, embankments and sunken lots beside a street at their own height, while the road
and what lies within ``verge_from`` of it keep the slope, bumps and swell alone.
Distances are taken at each lattice index's world position nearest the centre of the
road's bounding box, so the verge follows the road exactly within half a period
(TEXTURE / 2 cells) of that centre, and along a straight road everywhere.

Being anchored in the world and piecewise planar, the ground is the same surface from
every pose and is met exactly: :mod:`lidar_sim.static` casts the lattice's triangles with
Embree (built once per anchor, like the structures) and recomputes each range from the
hit triangle's plane. Ground points therefore lie on the surface to float64 precision
and, the ground being static, their scene flow is the ego motion only. Without
roughness the ground is the sloped plane, met in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from lidar_sim.errors import LidarSimError

TEXTURE = 256  # lattice vertices a side of the periodic texture
CLIP = 3.0  # texture values are clipped to +/- CLIP sd
VERGE_SMOOTH = 4.0  # [cells] smoothing of the verge's texture (plots and banks ~10 m)
VERGE_CLIP = 2.0  # [sd] the verge's texture is clipped tighter: a thinner slab to walk


@dataclass(frozen=True)
class Terrain:
    """Slope [m/m] along world x and y, roughness and undulation sd [m], lattice spacing
    [m], seed; and a road camber: the ground falls by ``camber`` [m/m] on both sides of
    the crown line ``y = crown_y`` (world), out to ``camber_width`` [m] from it (level
    beyond), sampled at the lattice vertices like the rest (periodic over TEXTURE cells
    across, as the textures); and a verge: ground farther than ``verge_from`` [m] from the
    ``road`` (lane segments ``(x0, y0, x1, y1, half_width)``, world) at its own height
    (sd ``verge_sd`` [m]), reached over a bank ``verge_ramp`` [m] wide."""

    slope_x: float = 0.0
    slope_y: float = 0.0
    roughness_sd: float = 0.0
    cell: float = 1.0
    seed: int = 0
    undulation_sd: float = 0.0
    camber: float = 0.0
    crown_y: float = 0.0
    camber_width: float = 0.0
    verge_sd: float = 0.0
    verge_from: float = 0.0
    verge_ramp: float = 2.0
    road: tuple[tuple[float, float, float, float, float], ...] = ()

    @property
    def verge(self) -> bool:
        """True when the terrain has a verge (an sd and a road to measure it from)."""
        return self.verge_sd > 0 and len(self.road) > 0

    @property
    def rough(self) -> bool:
        """True when the ground is a heightfield (not just a sloped plane)."""
        return self.roughness_sd > 0 or self.undulation_sd > 0 or self.verge or (
            self.camber > 0 and self.camber_width > 0)

    def __post_init__(self) -> None:
        vals = (self.slope_x, self.slope_y, self.roughness_sd, self.cell, self.undulation_sd,
                self.camber, self.crown_y, self.camber_width)
        if not all(np.isfinite(v) for v in vals):
            raise LidarSimError("terrain: values must be finite")
        if abs(self.slope_x) > 0.2 or abs(self.slope_y) > 0.2:
            raise LidarSimError("terrain: slopes must be within +/-0.2 m/m")
        if not (0.0 <= self.roughness_sd <= 0.3 and 0.0 <= self.undulation_sd <= 0.3
                and 0.1 <= self.cell <= 10.0):
            raise LidarSimError("terrain: need 0 <= roughness_sd, undulation_sd <= 0.3 m, "
                                "0.1 <= cell <= 10 m")
        if not (0.0 <= self.camber <= 0.05 and 0.0 <= self.camber_width <= 50.0):
            raise LidarSimError("terrain: need 0 <= camber <= 0.05 m/m, "
                                "0 <= camber_width <= 50 m")
        if not (np.isfinite([self.verge_sd, self.verge_from, self.verge_ramp]).all()
                and 0.0 <= self.verge_sd <= 0.3 and 0.0 <= self.verge_from <= 50.0
                and 0.1 <= self.verge_ramp <= 20.0):
            raise LidarSimError("terrain: need 0 <= verge_sd <= 0.3 m, 0 <= verge_from <= 50 m, "
                                "0.1 <= verge_ramp <= 20 m")
        seg = np.asarray(self.road, np.float64).reshape(-1, 5) if len(self.road) else None
        if seg is not None and not (np.isfinite(seg).all() and (seg[:, 4] > 0).all()):
            raise LidarSimError("terrain: road segments must be finite (x0, y0, x1, y1, "
                                "half_width > 0)")

    def plane(self, ground_z: float = 0.0) -> tuple[np.ndarray, float]:
        """The mean ground as ``n . p = offset``: unit normal (3,) (world, up), offset."""
        n = np.array([-self.slope_x, -self.slope_y, 1.0])
        norm = float(np.linalg.norm(n))
        return n / norm, float(ground_z) / norm

    def roughness(self, xy_world: np.ndarray) -> np.ndarray:
        """Heightfield ``r(x, y)`` [m] at ``(N, 2)`` world points."""
        xy = np.asarray(xy_world, np.float64)
        if not self.rough:
            return np.zeros(len(xy))
        q = xy / self.cell
        ij = np.floor(q)
        u, v = (q - ij).T
        i, j = ij.T.astype(np.int64)
        h00, h10, h01, h11 = self._corners(i, j)
        lower = u + v <= 1.0
        return np.where(lower, h00 + (h10 - h00) * u + (h01 - h00) * v,
                        h11 + (h11 - h01) * (u - 1.0) + (h11 - h10) * (v - 1.0))

    def height(self, xy_world: np.ndarray, ground_z: float = 0.0) -> np.ndarray:
        """Ground height [m] at ``(N, 2)`` world points."""
        xy = np.asarray(xy_world, np.float64)
        return ground_z + self.slope_x * xy[:, 0] + self.slope_y * xy[:, 1] + self.roughness(xy)

    def lift(self, boxes_world: np.ndarray) -> np.ndarray:
        """Boxes ``(M, 7)`` (standing on z = 0) moved up onto the terrain: ``z +=`` the
        terrain's height at each box centre. Yaw-only boxes do not tilt with the ground."""
        out = np.array(boxes_world, dtype=np.float64, copy=True).reshape(-1, 7)
        out[:, 2] += self.height(out[:, :2])
        return out

    def lattice(self) -> np.ndarray:
        """The heightfield's vertex values ``r`` on the periodic TEXTURE x TEXTURE lattice:
        vertex ``(i, j)`` at world ``(i cell, j cell)`` (indices modulo TEXTURE); read-only,
        cached."""
        return _lattice(self)

    def _corners(self, i: np.ndarray, j: np.ndarray):
        tex = self.lattice()
        i0, j0 = i & (TEXTURE - 1), j & (TEXTURE - 1)
        i1, j1 = (i0 + 1) & (TEXTURE - 1), (j0 + 1) & (TEXTURE - 1)
        return tex[i0, j0], tex[i1, j0], tex[i0, j1], tex[i1, j1]


@lru_cache(maxsize=8)
def _lattice(terrain: Terrain) -> np.ndarray:
    tex = (_texture(int(terrain.seed), 1.0) * terrain.roughness_sd
           + _texture(int(terrain.seed) + 1, 8.0) * terrain.undulation_sd)
    if terrain.camber > 0 and terrain.camber_width > 0:
        # the camber of column j: its y relative to the crown, wrapped to one period
        period = TEXTURE * terrain.cell
        y = np.arange(TEXTURE) * terrain.cell - terrain.crown_y
        y = (y + period / 2) % period - period / 2
        tex = tex - terrain.camber * np.minimum(np.abs(y), terrain.camber_width)[None, :]
    if terrain.verge:
        t = np.clip((road_distance(terrain) - terrain.verge_from) / terrain.verge_ramp, 0, 1)
        ramp = t * t * (3.0 - 2.0 * t)  # smoothstep: a bank with level top and foot
        verge = np.clip(_texture(int(terrain.seed) + 2, VERGE_SMOOTH), -VERGE_CLIP, VERGE_CLIP)
        tex = tex + terrain.verge_sd * verge * ramp
    tex.setflags(write=False)
    return tex


def road_distance(terrain: Terrain) -> np.ndarray:
    """Distance [m] of every lattice vertex (TEXTURE x TEXTURE) from the road's lane strips
    (0 on them), each index at its world position nearest the road's bounding-box centre."""
    seg = np.asarray(terrain.road, np.float64).reshape(-1, 5)
    period = TEXTURE * terrain.cell
    idx = np.arange(TEXTURE) * terrain.cell
    ends = np.concatenate([seg[:, :2], seg[:, 2:4]])
    centre = (ends.min(axis=0) + ends.max(axis=0)) / 2
    x = idx + period * np.round((centre[0] - idx) / period)
    y = idx + period * np.round((centre[1] - idx) / period)
    px, py = np.meshgrid(x, y, indexing="ij")
    best = np.full(px.shape, np.inf)
    for x0, y0, x1, y1, half in seg:  # point-to-segment distance minus the half width
        dx, dy = x1 - x0, y1 - y0
        t = np.clip(((px - x0) * dx + (py - y0) * dy) / max(dx * dx + dy * dy, 1e-12), 0, 1)
        np.minimum(best, np.hypot(px - x0 - t * dx, py - y0 - t * dy) - half, out=best)
    return np.maximum(best, 0.0)


@lru_cache(maxsize=8)
def _texture(seed: int, sigma: float) -> np.ndarray:
    """A smooth periodic field on the lattice (Gaussian-smoothed over ``sigma`` texels):
    unit sd, clipped to +/- CLIP (read-only)."""
    from scipy.ndimage import gaussian_filter

    noise = np.random.default_rng(seed).standard_normal((TEXTURE, TEXTURE))
    field = gaussian_filter(noise, sigma=sigma, mode="wrap")
    field = np.clip((field - field.mean()) / field.std(), -CLIP, CLIP)
    field.setflags(write=False)
    return field
