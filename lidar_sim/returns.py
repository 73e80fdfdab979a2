"""From exact hits to measured returns, hit by hit: return probability, intensity, noise.

One compiled pass (numba) over the hits of a scan applies the sensor model of a
:class:`~lidar_sim.spec.LidarSpec`: the ego-body shadow and the range/incidence-dependent
return probability of its :class:`~lidar_sim.spec.ReturnModel` (if any), the intensity,
dropout, range noise (with the beam footprint on inclined surfaces and the per-laser bias)
and the range limits, as docs/lidar_sim.md defines them. The random numbers come from
the scan's ``numpy.random.Generator`` in a fixed order per hit (return, texture,
dropout, noise), so the same seed gives the same bytes. Fused, the model costs about a
third of the same steps as separate numpy passes (each a temporary array per step, and
numpy's normal draws alone take 1.3 ms per 110 k values on a quiet core of a 2-core VM,
~2.5 ms under load).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from lidar_sim.spec import LidarSpec


@lru_cache(maxsize=8)
def _tables(spec: LidarSpec):
    """Per beam: gain, range bias, dropout probability; per ray: the shadow (read-only)."""
    n = spec.n_beams
    model = spec.returns
    gain = np.asarray(model.gain if model else np.ones(n), np.float32)
    bias = np.asarray(model.range_bias if model and model.range_bias else np.zeros(n))
    drop = np.broadcast_to(np.asarray(spec.dropout_prob, np.float64), (n,)).copy()
    shadow = spec.shadow_mask() if model else np.zeros(spec.n_rays, bool)
    return gain, bias, drop, np.ascontiguousarray(shadow)


def measure(spec: LidarSpec, gen: np.random.Generator, idx: np.ndarray, g: np.ndarray,
            t_all: np.ndarray, cos_all: np.ndarray, refl: np.ndarray, ring: np.ndarray):
    """The returns among the hits ``idx`` (ray indices, ascending; ``g`` the geometry index
    of each, -1 the ground): ``(idx, g, range, intensity)`` of the hits kept, in the same
    order, ``range`` the measured range [m] (float64) and ``intensity`` (float32).
    ``refl``: reflectance per geometry, ground last; ``ring``: beam of each ray."""
    gain, bias, drop, shadow = _tables(spec)
    model = spec.returns
    rho = np.asarray(refl, np.float32).copy()
    if model is not None:
        rho *= np.float32(model.reflectance_scale)
        rho[-1] = model.ground_reflectance
        params = np.array([model.power_range, model.dark_prob, model.incidence_floor,
                           model.texture_sigma, model.falloff_start, model.falloff_length,
                           model.quantum, 0.5e-3 * model.beam_divergence_mrad], np.float64)
    else:
        params = np.zeros(8)
    n = len(idx)
    idx_out = np.empty(n, np.int64)
    g_out = np.empty(n, np.int64)
    rng_m = np.empty(n)
    intensity = np.empty(n, np.float32)
    kept = _measure(gen, idx, g, t_all, cos_all, ring, rho, gain, bias, drop, shadow,
                    model is not None, params, float(spec.range_noise_sigma),
                    float(spec.min_range), float(spec.max_range), idx_out, g_out, rng_m,
                    intensity)
    return idx_out[:kept], g_out[:kept], rng_m[:kept], intensity[:kept]


@njit(cache=True, nogil=True)
def _measure(gen, idx, g, t_all, cos_all, ring, rho, gain, bias, drop, shadow, has_model,
             params, sigma0, min_range, max_range, idx_out, g_out, rng_out, int_out):
    power_range, dark_prob, floor_a, tex_sigma, fall0, fall_len, quantum, half_div = params
    one = np.float32(1.0)
    dark32 = np.float32(dark_prob)
    kept = 0
    for n in range(len(idx)):
        ray = idx[n]
        b = ring[ray]
        r = t_all[ray]
        c = np.float32(abs(cos_all[ray]))
        rho_n = rho[g[n]]
        value = np.float32(0.0)
        sigma = sigma0
        if has_model:
            if shadow[ray]:
                continue
            r32 = np.float32(max(r, 1e-3))
            power = rho_n * max(c, np.float32(0.05)) * (np.float32(power_range) / r32) ** 2
            u = np.float32(gen.random())
            returned, dark = _draw_return(u, power, dark32)
            if not returned:
                continue
            if dark:  # a dark return: intensity 0
                value = np.float32(0.0)
            else:
                texture = np.float32(gen.standard_normal())
                fall = max(r32 - np.float32(fall0), np.float32(0.0)) / np.float32(fall_len)
                value = (rho_n * (np.float32(floor_a) + (one - np.float32(floor_a)) * c)
                         * gain[b] * np.exp(np.float32(tex_sigma) * texture - fall))
                q = np.float32(quantum)
                value = min(np.floor(min(value, one) / q) * q, one)
            if sigma0 > 0.0:  # the footprint on an inclined surface spreads the range
                cc = min(c, one)
                tan_inc = min(np.sqrt(one - cc * cc) / max(cc, np.float32(1e-3)), 20.0)
                spread = half_div * tan_inc * r
                sigma = np.sqrt(sigma0 * sigma0 + spread * spread)
        else:
            value = min(c * rho_n, one)
        if drop[b] > 0.0 and gen.random() < drop[b]:
            continue
        if sigma0 > 0.0:
            r = r + sigma * gen.standard_normal() + bias[b]
        if min_range <= r <= max_range:
            idx_out[kept] = ray
            g_out[kept] = g[n]
            rng_out[kept] = r
            int_out[kept] = value
            kept += 1
    return kept


#: relative margin of :func:`_draw_return`'s shortcut: ~10x the error of float32
#: ``expm1`` (1 ulp, 2^-23 relative) and of the float32 product with ``dark_prob``
DECIDE_MARGIN = 1e-6


@njit(cache=True, nogil=True, inline="always")
def _draw_return(u, power, dark32):
    """Whether the uniform draw ``u`` (float32) makes a return of the float32 ``power``, and
    whether that return is dark: ``u < p`` and ``u < p * dark32`` (float32), ``p`` the
    float32 ``-expm1(-power)``.

    Both are first decided from ``q = 1 - exp(-power)`` in float64 (exact to 1e-15,
    ~4x cheaper than float32 ``expm1``), which settles them whenever ``u`` lies
    farther than ``DECIDE_MARGIN`` (relative) + 1e-15 from the threshold, far beyond the
    rounding of ``p`` and of the product: then the answer is the one ``p`` gives. The
    float32 ``p`` itself is computed only for the draws within that band (~1e-6 of them),
    so the decisions are always those of ``p``."""
    q = 1.0 - np.exp(-np.float64(power))
    uf = np.float64(u)
    eps = DECIDE_MARGIN * q + 1e-15
    if uf > q + eps:
        return False, False
    dq = q * np.float64(dark32)
    eps_d = 2.0 * eps  # the product's own float32 rounding on top
    if uf < q - eps and (uf < dq - eps_d or uf > dq + eps_d):
        return True, uf < dq
    p_return = -np.expm1(-power)
    return u < p_return, u < p_return * dark32
