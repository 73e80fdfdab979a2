"""First hits of rays on a rough :class:`~lidar_sim.terrain.Terrain`, exactly, without Embree.

The terrain is a triangulated heightfield on a world-anchored square lattice (see
:mod:`lidar_sim.terrain`). A ray meets it only while its height above the mean plane lies
between the lowest and the highest lattice value, so each ray walks the lattice cells it
crosses in that slab, in order (a 2-D DDA, Amanatides & Woo 1987), skips a cell when the
ray stays above the cell's highest corner, and intersects the cell's two triangles'
planes in float64. The first crossing found is the first hit: the range is exact to
float64 rounding and the point lies on the same triangles as :meth:`Terrain.height`
interpolates.

Why not Embree: a ground ray is the costly case of a BVH (it runs close above many small
triangles before it meets one); with the lattice's structure known, the walk visits a
few cells per ray, about 5x cheaper than the Embree cast of the same triangles (measured
on a shared 2-core CPU), and needs no mesh (nothing to build when the sensor moves).
Compiled with numba.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from lidar_sim.terrain import TEXTURE, Terrain

_EPS = 1e-9  # [m] tolerance at cell borders (a hit on a border belongs to both cells)


@lru_cache(maxsize=8)
def lattice_tables(terrain: Terrain) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Vertex values ``r`` of the periodic lattice (TEXTURE x TEXTURE), the highest corner of
    each cell, and the lowest and highest value overall (read-only, cached)."""
    tex = terrain.lattice()
    up = np.roll(tex, -1, axis=0)
    cmax = np.maximum(np.maximum(tex, up), np.maximum(np.roll(tex, -1, axis=1),
                                                      np.roll(up, -1, axis=1)))
    tex, cmax = np.ascontiguousarray(tex), np.ascontiguousarray(cmax)
    for a in (tex, cmax):
        a.setflags(write=False)
    return tex, cmax, float(tex.min()), float(tex.max())


def cast_terrain(terrain: Terrain, ground_z: float, origin_world: np.ndarray, rot: np.ndarray,
                 dirs_sensor: tuple[np.ndarray, np.ndarray, np.ndarray], t_max: float,
                 t_out: np.ndarray, cos_out: np.ndarray) -> None:
    """Exact first hit of every ray on the rough terrain within ``t_max``, written per ray.

    Args:
        terrain, ground_z: the surface ``ground_z + slope + r(x, y)`` (world frame).
        origin_world: sensor position (3,); rot: world-from-sensor rotation (3, 3).
        dirs_sensor: x, y, z columns of the unit ray directions, sensor frame, float64.
        t_max: longest range searched [m].
        t_out, cos_out: ``(R,)`` float64, filled with each ray's range [m] (inf: no hit)
            and cos(incidence) (the surface normal against the ray; negative when the ray
            comes from above; 0 without a hit).
    """
    tex, cmax, r_lo, r_hi = lattice_tables(terrain)
    _walk(np.asarray(origin_world, np.float64), np.asarray(rot, np.float64), *dirs_sensor,
          float(t_max), tex, cmax, r_lo, r_hi, float(terrain.cell), float(ground_z),
          float(terrain.slope_x), float(terrain.slope_y), t_out, cos_out)


@njit(cache=True, nogil=True, inline="always")
def _axis_steps(origin: float, d: float, index: int, cell: float):
    """The DDA along one axis for a ray from ``origin`` with direction component ``d``, now
    in lattice cell ``index``: the step (+1, -1 or 0), the range at which it next crosses a
    cell border, and the range between borders (inf when ``d`` is 0)."""
    if d == 0.0:
        return 0, np.inf, np.inf
    inv = 1.0 / d
    step = 1 if d > 0.0 else -1
    return step, ((index + (step > 0)) * cell - origin) * inv, abs(cell * inv)


@njit(cache=True, nogil=True)
def _walk(o, rot, sx_, sy_, sz_, t_max, tex, cmax, r_lo, r_hi, cell, gz, kx, ky, t_out, c_out):
    """Fill ``t_out`` (inf: no hit) and ``c_out`` ray by ray (see :func:`cast_terrain`)."""
    mask = TEXTURE - 1
    for n in range(len(sx_)):
        t_out[n] = np.inf
        c_out[n] = 0.0
        dx = rot[0, 0] * sx_[n] + rot[0, 1] * sy_[n] + rot[0, 2] * sz_[n]
        dy = rot[1, 0] * sx_[n] + rot[1, 1] * sy_[n] + rot[1, 2] * sz_[n]
        dz = rot[2, 0] * sx_[n] + rot[2, 1] * sy_[n] + rot[2, 2] * sz_[n]
        # height above the mean plane along the ray: g0 + g1 t; the surface is r in
        # [r_lo, r_hi]
        g0 = o[2] - gz - kx * o[0] - ky * o[1]
        g1 = dz - kx * dx - ky * dy
        if g1 < 0.0:  # (the slab and the cell bounds are widened by _EPS: a flat lattice
            # at its lowest value is met exactly at the slab's bottom)
            t0 = max((g0 - r_hi - _EPS) / -g1, 0.0)
            t1 = (g0 - r_lo + _EPS) / -g1
        elif g0 <= r_hi + _EPS:  # level or rising ray that starts inside the slab
            t0 = 0.0
            t1 = (r_hi + _EPS - g0) / g1 if g1 > 0.0 else t_max
        else:
            continue
        t1 = min(t1, t_max)
        if t0 > t1:
            continue
        # the cell of the entry point, and the DDA steps along x and y
        inv_c = 1.0 / cell
        i = int(np.floor((o[0] + t0 * dx) * inv_c))
        j = int(np.floor((o[1] + t0 * dy) * inv_c))
        step_x, tx, dtx = _axis_steps(o[0], dx, i, cell)
        step_y, ty, dty = _axis_steps(o[1], dy, j, cell)
        du, dv = dx * inv_c, dy * inv_c  # cell coordinates u, v per unit range
        t_in = t0
        while t_in <= t1:
            t_ex = min(tx, ty, t1)
            ci, cj = i & mask, j & mask
            g_low = g0 + g1 * (t_ex if g1 < 0.0 else t_in)  # the ray's lowest point here
            if g_low <= cmax[ci, cj] + _EPS:
                i1, j1 = (ci + 1) & mask, (cj + 1) & mask
                h00, h10, h01, h11 = tex[ci, cj], tex[i1, cj], tex[ci, j1], tex[i1, j1]
                # u + v - 1 along the segment: the diagonal splits it into the part in the
                # entry triangle ([t_in, t_m]) and the part in the other ([t_m, t_ex])
                s_in = (o[0] * inv_c - i + t_in * du) + (o[1] * inv_c - j + t_in * dv) - 1.0
                s_ex = s_in + (t_ex - t_in) * (du + dv)
                lower = s_in < 0.0 or (s_in == 0.0 and s_ex <= 0.0)
                t_m = t_ex
                if (s_in < 0.0 < s_ex) or (s_ex < 0.0 < s_in):  # crosses the diagonal
                    t_m = t_in + (t_ex - t_in) * s_in / (s_in - s_ex)
                best, best_a, best_b = np.inf, 0.0, 0.0
                for k in range(2):
                    lo_t, hi_t = (t_in, t_m) if k == 0 else (t_m, t_ex)
                    if k == 1 and t_m >= t_ex:
                        break
                    # plane r = base + a (x - xb) + b (y - yb) of the lower / upper triangle
                    if lower == (k == 0):
                        base, a, b = h00, (h10 - h00) * inv_c, (h01 - h00) * inv_c
                        xb, yb = i * cell, j * cell
                    else:
                        base, a, b = h11, (h11 - h01) * inv_c, (h11 - h10) * inv_c
                        xb, yb = (i + 1) * cell, (j + 1) * cell
                    den = g1 - a * dx - b * dy
                    if den == 0.0:
                        continue
                    th = (base + a * (o[0] - xb) + b * (o[1] - yb) - g0) / den
                    if lo_t - _EPS <= th <= hi_t + _EPS and th >= 0.0:
                        best, best_a, best_b = th, a, b
                        break
                if best < np.inf:
                    nx, ny = -(kx + best_a), -(ky + best_b)
                    t_out[n] = best
                    c_out[n] = (nx * dx + ny * dy + dz) / np.sqrt(nx * nx + ny * ny + 1.0)
                    break
            if t_ex >= t1:
                break
            if tx <= ty:
                i += step_x
                tx += dtx
            else:
                j += step_y
                ty += dty
            t_in = t_ex
