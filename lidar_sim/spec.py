"""Sensor models as data: beam pattern, timing, range limits and noise of a spinning LiDAR."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from lidar_sim.errors import LidarSimError


@dataclass(frozen=True)
class LidarSpec:
    """A spinning multi-beam LiDAR.

    Attributes:
        name: preset name (what ``--lidar`` accepts).
        elevations_deg: beam elevation angles [deg], one per beam; the ring index of a
            point is its index into this tuple.
        azimuth_steps: firings per revolution (every beam fires once per step).
        rotation_hz: revolutions per second [Hz] (= scans per second).
        min_range: returns closer than this are discarded [m].
        max_range: returns farther than this are discarded [m].
        mount_height: sensor height above the ground on the ego [m].
        range_noise_sigma: standard deviation of the Gaussian range noise [m].
        dropout_prob: probability that a return is lost; a float (all beams) or one
            value per beam.
    """

    name: str
    elevations_deg: tuple[float, ...]
    azimuth_steps: int
    rotation_hz: float = 10.0
    min_range: float = 1.0
    max_range: float = 120.0
    mount_height: float = 1.73
    range_noise_sigma: float = 0.02
    dropout_prob: float | tuple[float, ...] = field(default=0.0)

    def __post_init__(self) -> None:
        elev = tuple(float(e) for e in np.atleast_1d(np.asarray(self.elevations_deg, float)))
        object.__setattr__(self, "elevations_deg", elev)
        if not elev or not np.all(np.isfinite(elev)) or np.any(np.abs(elev) >= 90.0):
            raise LidarSimError(
                f"lidar spec {self.name!r}: elevations must be finite, in (-90, 90) deg"
            )
        if int(self.azimuth_steps) != self.azimuth_steps or self.azimuth_steps < 1:
            raise LidarSimError(
                f"lidar spec {self.name!r}: azimuth_steps must be a positive integer"
            )
        object.__setattr__(self, "azimuth_steps", int(self.azimuth_steps))
        if not (np.isfinite(self.rotation_hz) and self.rotation_hz > 0):
            raise LidarSimError(f"lidar spec {self.name!r}: rotation_hz must be > 0")
        if not (0.0 <= self.min_range < self.max_range < np.inf):
            raise LidarSimError(
                f"lidar spec {self.name!r}: need 0 <= min_range < max_range (finite), "
                f"got {self.min_range}, {self.max_range}"
            )
        if not (np.isfinite(self.range_noise_sigma) and self.range_noise_sigma >= 0):
            raise LidarSimError(f"lidar spec {self.name!r}: range_noise_sigma must be >= 0")
        drop = self.dropout_prob
        if np.ndim(drop) == 0:
            drop = float(drop)
        else:
            drop = tuple(float(p) for p in drop)
            if len(drop) != len(elev):
                raise LidarSimError(
                    f"lidar spec {self.name!r}: dropout_prob has {len(drop)} values for "
                    f"{len(elev)} beams"
                )
        if not np.all((np.asarray(drop) >= 0) & (np.asarray(drop) <= 1)):
            raise LidarSimError(f"lidar spec {self.name!r}: dropout_prob must be in [0, 1]")
        object.__setattr__(self, "dropout_prob", drop)

    @property
    def n_beams(self) -> int:
        """Number of beams (rings)."""
        return len(self.elevations_deg)

    @property
    def n_rays(self) -> int:
        """Rays per revolution (beams x azimuth steps)."""
        return self.n_beams * self.azimuth_steps

    @property
    def period(self) -> float:
        """Duration of one revolution [s]."""
        return 1.0 / self.rotation_hz

    def noiseless(self) -> LidarSpec:
        """A copy without range noise and dropout (exact geometry, for tests and truth)."""
        return replace(self, range_noise_sigma=0.0, dropout_prob=0.0)

    def azimuths_rad(self) -> np.ndarray:
        """Azimuth of each firing step [rad], in firing order.

        The head spins clockwise seen from above (as Velodyne sensors do), starting
        facing backwards: step ``a`` points at ``pi - 2 pi a / azimuth_steps`` (wrapped),
        so the forward direction (+x) is the middle step ``azimuth_steps // 2``.
        """
        a = np.arange(self.azimuth_steps, dtype=np.float64)
        az = np.pi - 2.0 * np.pi * a / self.azimuth_steps
        return (az + np.pi) % (2.0 * np.pi) - np.pi

    def time_offsets(self) -> np.ndarray:
        """Firing time of each azimuth step relative to the forward-facing step [s]."""
        a = np.arange(self.azimuth_steps, dtype=np.float64)
        return (a - self.azimuth_steps // 2) / (self.azimuth_steps * self.rotation_hz)

    def ray_directions(self) -> np.ndarray:
        """Unit ray directions in the sensor frame, ``(azimuth_steps * n_beams, 3)`` float64.

        Ordered azimuth-major (firing order): ray ``i`` is beam ``i % n_beams`` at azimuth
        step ``i // n_beams``. The array is cached and read-only.
        """
        return _ray_directions(self.elevations_deg, self.azimuth_steps)


@lru_cache(maxsize=16)
def _ray_directions(elevations_deg: tuple[float, ...], azimuth_steps: int) -> np.ndarray:
    el = np.deg2rad(np.asarray(elevations_deg))[None, :]
    a = np.arange(azimuth_steps, dtype=np.float64)
    az = (np.pi - 2.0 * np.pi * a / azimuth_steps)[:, None]
    dirs = np.stack(
        [
            np.cos(el) * np.cos(az),
            np.cos(el) * np.sin(az),
            np.broadcast_to(np.sin(el), (azimuth_steps, el.shape[1])),
        ],
        axis=-1,
    ).reshape(-1, 3)
    dirs.setflags(write=False)
    return dirs


# HDL-64E: two 32-laser blocks, the upper one about 1/3 deg apart and the lower one
# about 1/2 deg apart, spanning +2 .. -24.8 deg (KITTI's description of its sensor).
_HDL64E_ELEV = tuple(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.87, -24.8, 32)]))
# VLP-32C: non-uniform pattern, dense around the horizon, +15 .. -25 deg (datasheet).
_VLP32C_ELEV = (
    15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0,
    -0.333, -0.667, -1.0, -1.333, -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0,
    -4.667, -5.333, -6.148, -7.254, -8.843, -11.31, -15.639, -25.0,
)  # fmt: skip

PRESETS: dict[str, LidarSpec] = {
    "hdl64e": LidarSpec(
        "hdl64e", _HDL64E_ELEV, 2000, 10.0, min_range=1.0, max_range=120.0,
        mount_height=1.73, range_noise_sigma=0.02, dropout_prob=0.0,
    ),
    "vlp32c": LidarSpec(
        "vlp32c", _VLP32C_ELEV, 1800, 10.0, min_range=1.0, max_range=200.0,
        mount_height=1.73, range_noise_sigma=0.03, dropout_prob=0.0,
    ),
    "vlp16": LidarSpec(
        "vlp16", tuple(np.linspace(15.0, -15.0, 16)), 1800, 10.0, min_range=1.0,
        max_range=100.0, mount_height=1.73, range_noise_sigma=0.03, dropout_prob=0.0,
    ),
    # Ouster OS1-128: 128 beams uniformly over a 45 deg vertical field, 2048 columns.
    "os128": LidarSpec(
        "os128", tuple(np.linspace(22.5, -22.5, 128)), 2048, 10.0, min_range=0.5,
        max_range=120.0, mount_height=1.73, range_noise_sigma=0.03, dropout_prob=0.0,
    ),
}  # fmt: skip


def register_preset(spec: LidarSpec, *, replace: bool = False) -> LidarSpec:
    """Add a sensor preset under ``spec.name`` (lower-cased), the one step a new sensor takes.

    lidar_sim keeps its own registry (this dict) so that it imports nothing of flowmot;
    after registration the name works everywhere a preset is named (``flowmot simulate
    --lidar``, the env's ``config["lidar"]``). Registering a taken name raises
    ``LidarSimError`` unless ``replace=True``.
    """
    if not isinstance(spec, LidarSpec):
        raise LidarSimError(f"register_preset needs a LidarSpec, got {type(spec).__name__}")
    key = spec.name.strip().lower()
    if key in PRESETS and not replace:
        raise LidarSimError(f"lidar preset {key!r} is already registered")
    PRESETS[key] = spec
    return spec


def get_lidar_spec(name: str) -> LidarSpec:
    """The preset called ``name`` (case-insensitive).

    Raises:
        LidarSimError: for an unknown name; the message lists the presets.
    """
    key = str(name).strip().lower()
    if key not in PRESETS:
        raise LidarSimError(f"unknown lidar preset {name!r}; choose one of: {', '.join(PRESETS)}")
    return PRESETS[key]
