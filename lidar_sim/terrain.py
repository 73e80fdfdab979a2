"""Ground that is not a level plane: a world-anchored slope plus a rough heightfield.

The ground height at world ``(x, y)`` is ``ground_z + slope_x x + slope_y y + r(x, y)``.
``r`` is a triangulated heightfield on a world-anchored square lattice (spacing
``cell``): vertex ``(i, j)`` at ``(i cell, j cell)`` has height ``roughness_sd * T[i, j]``
with ``T`` a smooth periodic 256 x 256 random texture (unit sd, clipped to +/-3, fixed by
``seed``); each cell is split along its ``u + v = 1`` diagonal into two planar triangles.

Being anchored in the world and piecewise planar, the ground is the same surface from
every pose and is met exactly: a ray is marched cell by cell through the slab where the
surface can be (``|r| <= 3 sd``), and in each cell intersected in closed form with its two
triangles. Ground points therefore lie on the surface to float64 precision and, the
ground being static, their scene flow is the ego motion only. Without roughness the
ground is the sloped plane, met in one step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from lidar_sim.errors import LidarSimError

TEXTURE = 256  # lattice vertices a side of the periodic texture
CLIP = 3.0  # texture values are clipped to +/- CLIP sd
MAX_CELLS = 64  # cells marched per ray at most (grazing rays far away)


@dataclass(frozen=True)
class Terrain:
    """Slope [m/m] along world x and y, roughness sd [m], lattice spacing [m], seed."""

    slope_x: float = 0.0
    slope_y: float = 0.0
    roughness_sd: float = 0.0
    cell: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        vals = (self.slope_x, self.slope_y, self.roughness_sd, self.cell)
        if not all(np.isfinite(v) for v in vals):
            raise LidarSimError("terrain: values must be finite")
        if abs(self.slope_x) > 0.2 or abs(self.slope_y) > 0.2:
            raise LidarSimError("terrain: slopes must be within +/-0.2 m/m")
        if not (0.0 <= self.roughness_sd <= 0.3) or not (0.1 <= self.cell <= 10.0):
            raise LidarSimError("terrain: need 0 <= roughness_sd <= 0.3 m, 0.1 <= cell <= 10 m")

    def plane(self, ground_z: float = 0.0) -> tuple[np.ndarray, float]:
        """The mean ground as ``n . p = offset``: unit normal (3,) (world, up), offset."""
        n = np.array([-self.slope_x, -self.slope_y, 1.0])
        norm = float(np.linalg.norm(n))
        return n / norm, float(ground_z) / norm

    def roughness(self, xy_world: np.ndarray) -> np.ndarray:
        """Heightfield ``r(x, y)`` [m] at ``(N, 2)`` world points."""
        xy = np.asarray(xy_world, np.float64)
        if self.roughness_sd == 0.0:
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

    def _corners(self, i: np.ndarray, j: np.ndarray):
        tex = _texture(int(self.seed)) * self.roughness_sd
        i0, j0 = i & (TEXTURE - 1), j & (TEXTURE - 1)
        i1, j1 = (i0 + 1) & (TEXTURE - 1), (j0 + 1) & (TEXTURE - 1)
        return tex[i0, j0], tex[i1, j0], tex[i0, j1], tex[i1, j1]

    def intersect(self, origin_world: np.ndarray, dirs_world: np.ndarray, ground_z: float,
                  t_max: float) -> tuple[np.ndarray, np.ndarray]:
        """First ground hit of every ray: range ``t`` (``inf`` where there is none within
        ``t_max``) and cos(incidence) of the hit facet (negative: the ray goes down onto it).

        Args:
            origin_world: (3,) ray origin; dirs_world: (R, 3) unit directions, world frame.
        """
        o = np.asarray(origin_world, np.float64)
        d = np.asarray(dirs_world, np.float64)
        n_w, offset = self.plane(ground_z)
        cos = d @ n_w
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = (offset - o @ n_w) / cos
        t = np.where((t_plane > 0) & (t_plane <= t_max), t_plane, np.inf)
        if self.roughness_sd == 0.0:
            return t, cos
        # Height of the ray above the sloped plane: a + b t (b < 0 going down).
        a = o[2] - (ground_z + self.slope_x * o[0] + self.slope_y * o[1])
        b = d[:, 2] - self.slope_x * d[:, 0] - self.slope_y * d[:, 1]
        r_max = CLIP * self.roughness_sd
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = np.maximum((r_max - a) / b, 0.0)
            t_hi = (-r_max - a) / b
        live = np.flatnonzero((b < 0) & (t_lo <= t_max))
        t = np.full(len(d), np.inf)
        cos_hit = cos.copy()
        self._march(o, d, a, b, t_lo, t_hi, t_max, live, t, cos_hit)
        return t, cos_hit

    def _march(self, o, d, a, b, t_lo, t_hi, t_max, live, t_out, cos_out) -> None:
        """Cell-by-cell search of the first facet hit of the rays ``live`` (in place)."""
        c = self.cell
        t_in = t_lo[live]
        k = live
        for _ in range(MAX_CELLS):
            if len(k) == 0:
                break
            dk = d[k]
            p = o[None, :2] + dk[:, :2] * t_in[:, None] + 1e-9 * dk[:, :2]
            ij = np.floor(p / c)
            # where the ray leaves this cell (xy lattice lines)
            with np.errstate(divide="ignore", invalid="ignore"):
                nxt = np.where(dk[:, :2] > 0, (ij + 1) * c, ij * c)
                t_cross = (nxt - o[None, :2]) / dk[:, :2]
            t_cross = np.where(np.abs(dk[:, :2]) > 1e-12, t_cross, np.inf)
            t_out_cell = np.minimum(t_cross.min(axis=1), t_hi[k])
            i, j = ij.T.astype(np.int64)
            h00, h10, h01, h11 = self._corners(i, j)
            x0, y0 = i * c, j * c
            best = np.full(len(k), np.inf)
            best_g = np.zeros((len(k), 2))
            for lower in (True, False):
                # facet r = e + gx (x - x0) + gy (y - y0); u = (x - x0)/c, v = (y - y0)/c
                if lower:
                    gx, gy, e = (h10 - h00) / c, (h01 - h00) / c, h00
                else:
                    gx, gy = (h11 - h01) / c, (h11 - h10) / c
                    e = h11 - gx * c - gy * c
                # a + b t = e + gx (ox + t dx - x0) + gy (oy + t dy - y0)
                num = e + gx * (o[0] - x0) + gy * (o[1] - y0) - a
                den = b[k] - gx * dk[:, 0] - gy * dk[:, 1]
                with np.errstate(divide="ignore", invalid="ignore"):
                    th = num / den
                ok = np.isfinite(th) & (th >= t_in - 1e-9) & (th <= t_out_cell + 1e-9)
                u = (o[0] + th * dk[:, 0] - x0) / c
                v = (o[1] + th * dk[:, 1] - y0) / c
                ok &= (u + v <= 1.0 + 1e-9) if lower else (u + v >= 1.0 - 1e-9)
                better = ok & (th < best)
                best = np.where(better, th, best)
                best_g[better] = np.stack([gx, gy], axis=1)[better]
            found = np.isfinite(best)
            if found.any():
                kf = k[found]
                gx_t = best_g[found, 0] + self.slope_x
                gy_t = best_g[found, 1] + self.slope_y
                nrm = np.stack([-gx_t, -gy_t, np.ones(len(kf))], axis=1)
                nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
                t_hit = best[found]
                t_out[kf] = np.where(t_hit <= t_max, t_hit, np.inf)
                cos_out[kf] = np.einsum("ij,ij->i", d[kf], nrm)
            go_on = ~found & (t_out_cell < t_hi[k]) & (t_out_cell <= t_max)
            k, t_in = k[go_on], t_out_cell[go_on]


@lru_cache(maxsize=8)
def _texture(seed: int) -> np.ndarray:
    """A smooth periodic field on the lattice: unit sd, clipped to +/- CLIP (read-only)."""
    from scipy.ndimage import gaussian_filter

    noise = np.random.default_rng(seed).standard_normal((TEXTURE, TEXTURE))
    field = gaussian_filter(noise, sigma=1.0, mode="wrap")
    field = np.clip((field - field.mean()) / field.std(), -CLIP, CLIP)
    field.setflags(write=False)
    return field
