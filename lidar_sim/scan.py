"""The :class:`Scan` record and its assembly from per-ray hits (noise, dropout, labels).

Both casters (:func:`lidar_sim.cast_scan`, :func:`lidar_sim.cast_scan_rolling`) find each
ray's first hit their own way and hand the per-ray results to :func:`assemble_scan`,
which applies the sensor's return model (:mod:`lidar_sim.returns`) and fills the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from lidar_sim.errors import LidarSimError
from lidar_sim.rays import ray_arrays
from lidar_sim.returns import measure
from lidar_sim.spec import LidarSpec


@dataclass(frozen=True, eq=False)
class Scan:
    """One LiDAR revolution, sensor frame (x forward, y left, z up).

    Points are in firing order (azimuth step, then beam).

    Attributes:
        points: ``(N, 4)`` float32 x, y, z [m], intensity in [0, 1].
        instance: ``(N,)`` int32 actor id, -1 for ground and structures.
        ground: ``(N,)`` bool, True for ground-plane returns.
        ring: ``(N,)`` int16 beam index into ``spec.elevations_deg``.
        azimuth_index: ``(N,)`` int32 firing step (0 .. azimuth_steps - 1).
        range: ``(N,)`` float32 measured range [m] (with noise).
        time_offset: ``(N,)`` float32 firing time relative to the forward-facing step [s].
        sensor_inside: ids of actors (not excluded) whose box contains the sensor.
        deskewed: rolling-shutter scans only (else None): ``(N, 3)`` float32, where each
            point's surface is at the scan's reference time, in the reference sensor
            frame (ego and object motion during the sweep removed).
    """

    points: np.ndarray
    instance: np.ndarray
    ground: np.ndarray
    ring: np.ndarray
    azimuth_index: np.ndarray
    range: np.ndarray
    time_offset: np.ndarray
    sensor_inside: tuple[int, ...] = ()
    deskewed: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    @property
    def xyz(self) -> np.ndarray:
        """``(N, 3)`` float32 point coordinates, sensor frame."""
        return self.points[:, :3]


def check_pose(pose: np.ndarray, what: str = "sensor pose") -> np.ndarray:
    """Validate a 4x4 rigid transform and return it as float64."""
    try:
        t = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError):
        raise LidarSimError(f"{what} is not numeric") from None
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise LidarSimError(f"{what} must be a finite 4x4 matrix, got shape {t.shape}")
    rot = t[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise LidarSimError(f"{what}: the 3x3 block is not a rotation")
    if not np.allclose(t[3], [0, 0, 0, 1]):
        raise LidarSimError(f"{what}: last row must be [0, 0, 0, 1]")
    return t


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """The Generator given, or a new one from an integer seed (None: fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise LidarSimError(
        f"rng must be a numpy Generator or an integer seed, got {type(rng).__name__}"
    )


def empty_scan(inside: tuple[int, ...], deskewed: bool = False) -> Scan:
    """A scan with no points (``deskewed`` empty too for rolling-shutter scans)."""
    return Scan(
        np.zeros((0, 4), np.float32), np.zeros(0, np.int32), np.zeros(0, bool),
        np.zeros(0, np.int16), np.zeros(0, np.int32), np.zeros(0, np.float32),
        np.zeros(0, np.float32), inside, np.zeros((0, 3), np.float32) if deskewed else None,
    )  # fmt: skip


def assemble_scan(
    spec: LidarSpec,
    gen: np.random.Generator,
    returned: np.ndarray,
    t_all: np.ndarray,
    cos_all: np.ndarray,
    geom_id: np.ndarray,
    refl: np.ndarray,
    label_of: np.ndarray,
    inside: tuple[int, ...],
    deskew=None,
    ground_of: np.ndarray | None = None,
) -> Scan:
    """Noise, dropout, range limits and the :class:`Scan` arrays from per-ray hit results.

    Args:
        returned: ``(R,)`` bool, the ray hit something; ``t_all`` its exact range,
            ``cos_all`` cos(incidence), ``geom_id`` the geometry index (-1 ground).
        refl, label_of: reflectance and instance label per geometry, ground last.
        deskew: optional ``f(ray_idx, range, geom_idx) -> (N, 3)`` for rolling-shutter scans.
        ground_of: per geometry (ground last), True where its points are ground; None:
            only the ground itself.
    """
    rays = ray_arrays(spec)
    idx = np.flatnonzero(returned)
    if len(idx) == 0:
        return empty_scan(inside, deskew is not None)

    g = np.take(geom_id, idx)  # -1 (ground) indexes the last entry of per-geometry tables
    idx, g, rng_m, intensity = measure(spec, gen, idx, g, t_all, cos_all, refl, rays.ring)
    if ground_of is None:
        ground_of = np.zeros(len(label_of), bool)
        ground_of[-1] = True
    n = len(idx)
    points = np.empty((n, 4), np.float32)
    ring, azimuth = np.empty(n, np.int16), np.empty(n, np.int32)
    r32, time_offset = np.empty(n, np.float32), np.empty(n, np.float32)
    instance, ground = np.empty(n, np.int32), np.empty(n, bool)
    _fill_scan(idx, g, rng_m, intensity, *rays.cols32, rays.ring, rays.azimuth, rays.time,
               np.asarray(label_of, np.int32), np.asarray(ground_of, bool),
               points, ring, azimuth, r32, time_offset, instance, ground)
    return Scan(
        points=points,
        instance=instance,
        ground=ground,
        ring=ring,
        azimuth_index=azimuth,
        range=r32,
        time_offset=time_offset,
        sensor_inside=inside,
        deskewed=None if deskew is None else deskew(idx, rng_m, g).astype(np.float32),
    )


@njit(cache=True, nogil=True)
def _fill_scan(idx, g, rng_m, intensity, dx, dy, dz, ring_of, azimuth_of, time_of, label_of,
               ground_of, points, ring, azimuth, r32, time_offset, instance, ground):
    """The :class:`Scan` arrays of the returns ``idx`` (rays) in one pass: each point is the
    float32 product of its ray's float32 direction and float32 range (within 2 ulp of the
    float64 point); ``g`` indexes the per-geometry tables (-1: the ground, last)."""
    for n in range(len(idx)):
        ray = idx[n]
        r = np.float32(rng_m[n])
        points[n, 0] = dx[ray] * r
        points[n, 1] = dy[ray] * r
        points[n, 2] = dz[ray] * r
        points[n, 3] = intensity[n]
        r32[n] = r
        ring[n] = ring_of[ray]
        azimuth[n] = azimuth_of[ray]
        time_offset[n] = time_of[ray]
        instance[n] = label_of[g[n]]
        ground[n] = ground_of[g[n]]
