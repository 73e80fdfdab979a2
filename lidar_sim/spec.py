"""Sensor models as data: beam pattern, timing, range limits and noise of a spinning LiDAR."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from lidar_sim.errors import LidarSimError


@dataclass(frozen=True)
class ReturnModel:
    """What makes a real sensor's returns differ from exact geometry (docs/lidar_sim.md).

    A ray that hits a surface at range ``r`` with cos(incidence) ``c`` and reflectance
    ``rho`` returns with probability ``1 - exp(-rho * max(c, 0.05) * (power_range / r)^2)``
    (received power falls with range and incidence); rays of beam ``b >= ring`` whose
    azimuth lies in ``[az_lo, az_hi]`` deg of an entry of ``shadow`` never return (the
    ego's own body). Intensity is
    ``rho * (incidence_floor + (1 - incidence_floor) * c) * gain[b] * texture * falloff(r)``,
    with ``texture`` log-normal (sd ``texture_sigma``), ``falloff`` 1 up to
    ``falloff_start`` and ``exp(-(r - falloff_start) / falloff_length)`` beyond, clipped
    to [0, 1] and floored to multiples of ``quantum`` (KITTI stores 0.01 steps).
    Actor reflectances are scaled by ``reflectance_scale``; the ground uses
    ``ground_reflectance``. A share ``dark_prob`` of returns reads intensity 0 (KITTI
    stores 0 for about a fifth of its returns). The range noise grows with the beam's
    footprint on an inclined surface: ``sd = sqrt(range_noise_sigma^2 + (r * div / 2 *
    tan(incidence))^2)``, ``div = beam_divergence_mrad`` (tan capped at 20). Each laser
    adds its own constant ``range_bias[b]`` [m] (a multi-laser head's residual distance
    calibration error; empty: none).
    """

    power_range: float
    gain: tuple[float, ...]
    shadow: tuple[tuple[int, float, float], ...] = ()
    incidence_floor: float = 0.8
    texture_sigma: float = 0.35
    falloff_start: float = 35.0
    falloff_length: float = 8.0
    quantum: float = 0.01
    reflectance_scale: float = 0.5
    ground_reflectance: float = 0.26
    dark_prob: float = 0.23
    beam_divergence_mrad: float = 2.0
    range_bias: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        gain = tuple(float(g) for g in self.gain)
        object.__setattr__(self, "gain", gain)
        bias = tuple(float(b) for b in self.range_bias)
        object.__setattr__(self, "range_bias", bias)
        if bias and (len(bias) != len(gain) or not all(abs(b) < 1.0 for b in bias)):
            raise LidarSimError("return model: range_bias needs one value per beam, |b| < 1 m")
        shadow = tuple((int(r), float(a), float(b)) for r, a, b in self.shadow)
        object.__setattr__(self, "shadow", shadow)
        values = (self.power_range, self.incidence_floor, self.texture_sigma,
                  self.falloff_start, self.falloff_length, self.quantum,
                  self.reflectance_scale, self.ground_reflectance, self.dark_prob,
                  self.beam_divergence_mrad, *gain)
        if not all(np.isfinite(v) and v >= 0 for v in values) or self.power_range <= 0:
            raise LidarSimError("return model: parameters must be finite and >= 0 "
                                "(power_range > 0)")
        if self.falloff_length <= 0 or self.incidence_floor > 1 or self.dark_prob > 1:
            raise LidarSimError("return model: need falloff_length > 0, incidence_floor <= 1, "
                                "dark_prob <= 1")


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
        returns: range/incidence-dependent return probability, ego-body shadow and
            intensity model (:class:`ReturnModel`); None: every hit returns and intensity
            is ``reflectance * |cos(incidence)|`` (the idealised sensor).
        mount_pitch_deg, mount_roll_deg: mounting tilt of the sensor on the ego [deg]
            (pitch positive nose-down, roll positive left side up), applied by
            :func:`lidar_sim.sensor_pose` callers through ``spec.mount_rotation()``.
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
    returns: ReturnModel | None = None
    mount_pitch_deg: float = 0.0
    mount_roll_deg: float = 0.0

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
        if self.returns is not None:
            if not isinstance(self.returns, ReturnModel):
                raise LidarSimError(f"lidar spec {self.name!r}: returns must be a ReturnModel")
            if len(self.returns.gain) != len(elev):
                raise LidarSimError(
                    f"lidar spec {self.name!r}: return model has {len(self.returns.gain)} "
                    f"gains for {len(elev)} beams"
                )
        if not (np.isfinite(self.mount_pitch_deg) and np.isfinite(self.mount_roll_deg)
                and abs(self.mount_pitch_deg) < 10 and abs(self.mount_roll_deg) < 10):
            raise LidarSimError(f"lidar spec {self.name!r}: mounting tilt must be within 10 deg")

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
        """A copy without range noise, dropout and return model (exact geometry: every hit
        returns), for tests and truth. The mounting tilt is kept."""
        return replace(self, range_noise_sigma=0.0, dropout_prob=0.0, returns=None)

    def mount_rotation(self) -> np.ndarray:
        """Ego-from-sensor rotation (3, 3) of the mounting tilt (pitch about y, then roll
        about x); the identity for a level sensor."""
        p, r = np.radians(self.mount_pitch_deg), np.radians(self.mount_roll_deg)
        ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
        rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
        return ry @ rx

    def shadow_mask(self) -> np.ndarray:
        """``(n_rays,)`` bool in ray order, True for rays the ego's body blocks (read-only)."""
        return _shadow_mask(self.returns.shadow if self.returns else (), self.n_beams,
                            self.azimuth_steps)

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


@lru_cache(maxsize=16)
def _shadow_mask(shadow: tuple[tuple[int, float, float], ...], n_beams: int,
                 azimuth_steps: int) -> np.ndarray:
    a = np.arange(azimuth_steps, dtype=np.float64)
    az = np.degrees((np.pi - 2.0 * np.pi * a / azimuth_steps + np.pi) % (2.0 * np.pi) - np.pi)
    beam = np.arange(n_beams)
    mask = np.zeros((azimuth_steps, n_beams), bool)
    for ring, lo, hi in shadow:
        mask |= ((az >= lo) & (az <= hi))[:, None] & (beam >= ring)[None, :]
    mask = mask.reshape(-1)
    mask.setflags(write=False)
    return mask


# HDL-64E, idealised: two 32-laser blocks, the upper one about 1/3 deg apart and the lower
# one about 1/2 deg apart, spanning +2 .. -24.8 deg (KITTI's description of its sensor).
_HDL64E_IDEAL_ELEV = tuple(
    np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.87, -24.8, 32)])
)
# HDL-64E as KITTI's unit fired (2011-09-26 rig): the median elevation atan2(z, r_xy) of
# each laser's points over the 40 real scans of ../shared/data/kitti-raw-2011_09_26-sample
# (lasers read from the file order, see flowmot.scan_stats.rings_of). Uneven steps
# (0.22-0.44 deg upper block, 0.36-0.62 deg lower block), +2.60 .. -23.61 deg.
_HDL64E_ELEV = (
    2.60, 2.26, 2.01, 1.58, 1.33, 0.94, 0.67, 0.29, -0.05, -0.44, -0.73, -1.07, -1.45, -1.78,
    -2.11, -2.47, -2.76, -3.13, -3.40, -3.79, -4.08, -4.43, -4.75, -5.07, -5.46, -5.79, -6.08,
    -6.37, -6.75, -7.11, -7.33, -7.72, -8.33, -8.85, -9.33, -9.73, -10.20, -10.79, -11.29,
    -11.71, -12.16, -12.58, -13.12, -13.63, -14.21, -14.64, -15.13, -15.49, -16.11, -16.62,
    -17.19, -17.64, -18.14, -18.54, -19.00, -19.54, -20.05, -20.65, -21.14, -21.54, -21.99,
    -22.61, -23.14, -23.61,
)  # fmt: skip
# Per-laser intensity gains: real lasers differ (on the sample, the share of returns with
# intensity < 0.02 ranges 0.11-0.85 by laser). Not a calibration: a fixed log-normal draw
# (seed 64, sd 0.35) so that the spread is alike; the same numbers every run.
_HDL64E_GAIN = tuple(
    float(g) for g in np.exp(np.random.default_rng(64).normal(0.0, 0.35, 64)).round(3)
)
# The ego's body in the real sample: the lowest lasers return nothing behind the car
# (|azimuth| > 150-160 deg), over the bonnet (|azimuth| < 10 deg) and at -78..-62 deg
# (measured per laser and 10 deg sector on the 40 real scans). (first laser, az_lo, az_hi).
_HDL64E_SHADOW = (
    (53, 160.0, 180.0), (53, -180.0, -160.0), (58, 150.0, 180.0), (58, -180.0, -150.0),
    (59, -10.0, 10.0), (50, -78.0, -62.0),
)  # fmt: skip
# 2000 firings a revolution: 1.3 M points/s / 10 Hz / 64 lasers (KITTI's description),
# and 0.18 deg, the median azimuth gap between neighbouring returns of a laser on the
# real sample.
# Per-laser range bias: each laser of a multi-laser head keeps a residual distance
# calibration error of a few cm (so neighbouring rings disagree on a wall). Not a
# calibration either: a fixed normal draw (seed 65, sd 2 cm).
_HDL64E_BIAS = tuple(
    float(b) for b in np.random.default_rng(65).normal(0.0, 0.02, 64).round(4)
)
# Per-laser dropout (structured by ring): the lasers at or below -8.3 deg (32-63) meet the
# ground within 12 m, where every ray returns in the model (received power is ample) and
# on a street almost every ray finds a surface; there, the real lasers return fewer points
# than their rays outside the ego-body shadow: 1 - (mean points per scan) / (2000 - shadowed
# rays), over the 40 real scans of ../shared/data/kitti-raw-2011_09_26-sample (0 to 24 %,
# the lowest lasers losing most). A laser's own misfires and weak receiver, as measured;
# the upper lasers (which may see the sky) get none.
_HDL64E_DROPOUT = (0.0,) * 32 + (
    0.0, 0.007, 0.0, 0.027, 0.066, 0.007, 0.002, 0.021, 0.005, 0.017, 0.139, 0.045, 0.113,
    0.079, 0.023, 0.073, 0.106, 0.024, 0.0, 0.032, 0.053, 0.0, 0.0, 0.0, 0.044, 0.089, 0.102,
    0.134, 0.143, 0.151, 0.164, 0.243,
)  # fmt: skip
HDL64E_RETURNS = ReturnModel(power_range=130.0, gain=_HDL64E_GAIN, shadow=_HDL64E_SHADOW,
                             range_bias=_HDL64E_BIAS)
# VLP-32C: non-uniform pattern, dense around the horizon, +15 .. -25 deg (datasheet).
_VLP32C_ELEV = (
    15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0,
    -0.333, -0.667, -1.0, -1.333, -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0,
    -4.667, -5.333, -6.148, -7.254, -8.843, -11.31, -15.639, -25.0,
)  # fmt: skip

PRESETS: dict[str, LidarSpec] = {
    # KITTI-like: real elevations, 80 m (nothing farther in KITTI's scans), the return
    # model above, and the ground plane tilt measured on the real sample (0.95 deg).
    "hdl64e": LidarSpec(
        "hdl64e", _HDL64E_ELEV, 2000, 10.0, min_range=1.0, max_range=80.0,
        mount_height=1.73, range_noise_sigma=0.02, dropout_prob=_HDL64E_DROPOUT,
        returns=HDL64E_RETURNS, mount_pitch_deg=0.9, mount_roll_deg=0.3,
    ),
    # The idealised HDL-64E (no sensor model): even beams, 120 m, every hit
    # returns, intensity = reflectance x |cos(incidence)|.
    "hdl64e-ideal": LidarSpec(
        "hdl64e-ideal", _HDL64E_IDEAL_ELEV, 2000, 10.0, min_range=1.0, max_range=120.0,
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
