"""Statistics of LiDAR scans that tell simulated scans from real ones (``flowmot scan-stats``).

Every statistic is defined once, in docs/lidar_sim.md ("Scan statistics"); the functions
here compute them from ``(N, 4)`` float32 scans (x, y, z [m] in the LiDAR frame, x forward,
z up; intensity in [0, 1]) and never read files, except :func:`scan_files`, which finds the
``.bin`` scans of a folder (the one I/O edge, kept next to the statistics it feeds).

Nothing here uses labels: ground, patches and rings are estimated from the points alone,
the same way for a simulated root and for real KITTI scans, so the two are comparable.

What is not a scan is not averaged in: a file with fewer than :data:`MIN_SCAN_POINTS`
points (0 bytes, a single point) is skipped with a warning and counted apart, and an
input with no scan left is an error. A ground plane needs 50 floor points; without them
the ground statistics of that scan are missing (``-``), never the starting guess.
Intensities outside [0, 1] (KITTI's reflectance range) and scans with more points than
``--rays-per-scan`` are errors naming the file.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowmot.errors import FlowMOTWarning, InputError

# Range bins [m] of the per-range ground statistics.
RANGE_BINS: tuple[tuple[float, float], ...] = (
    (2, 5), (5, 10), (10, 15), (15, 20), (20, 30), (30, 40), (40, 60),
)  # fmt: skip
RANGE_EDGES = np.arange(0.0, 100.5, 0.5)  # range histogram [m]
ELEV_EDGES = np.arange(-26.0, 6.01, 0.1)  # elevation histogram [deg]
INT_EDGES = np.linspace(-0.005, 1.005, 102)  # intensity: 0.01 bins centred on KITTI's steps
N_LASERS = 64
RAYS_PER_SCAN = 64 * 2000  # HDL-64E: 64 lasers x 2000 firings a revolution (1.3 M pts/s, 10 Hz)
GROUND_CELL = 2.0  # [m] BEV cell of the ground estimate
GROUND_BAND = 0.20  # [m] a ground point is at most this far above its cell's floor
PATCH = 1.0  # [m] voxel edge of the surface-thickness patches
PATCH_MIN_POINTS = 15
LOW_CLUTTER_HEIGHT = 2.5  # [m] above the ground plane
DARK = 0.02  # intensity below which a point is "dark"
#: A file with fewer points is no revolution of any supported sensor (a VLP-16, the
#: smallest, fires 28,800 rays a revolution; KITTI's scans hold ~120 k points).
MIN_SCAN_POINTS = 100
GROUND_MIN_POINTS = 50  # floor points a ground plane is fitted from


@dataclass(frozen=True)
class GroundFit:
    """The estimated ground of one scan: plane ``z = a x + b y + c`` and a per-point mask."""

    coef: np.ndarray  # (3,) a, b, c
    mask: np.ndarray  # (N,) bool
    measured: bool = True  # False: too few floor points, coef is the starting guess

    @property
    def height(self) -> float:
        """Sensor height above the plane [m] (distance from the origin to the plane)."""
        a, b, c = self.coef
        return float(-c / np.sqrt(1.0 + a * a + b * b))

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane's normal and the sensor's z axis [deg]."""
        a, b, _ = self.coef
        return float(np.degrees(np.arctan(np.hypot(a, b))))

    def height_above(self, xyz: np.ndarray) -> np.ndarray:
        """Vertical height of points above the plane [m]."""
        a, b, c = self.coef
        return xyz[:, 2] - (a * xyz[:, 0] + b * xyz[:, 1] + c)


def check_scan(points: np.ndarray, name: str = "scan") -> np.ndarray:
    """Validate an ``(N, 4)`` finite scan."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise InputError(f"{name}: expected an (N, 4) array, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise InputError(f"{name}: has non-finite values")
    return pts


def fit_ground(points: np.ndarray) -> GroundFit:
    """Ground estimate: lowest points of 2 m BEV cells, a trimmed least-squares plane.

    A point is ground when it lies within :data:`GROUND_BAND` of the lowest point of its
    2 m cell and that floor is within 0.4 m of the plane fitted through cell floors
    (3-40 m, refitted three times keeping residuals under 0.15 m).
    """
    xyz = np.asarray(points[:, :3], np.float64)
    n = len(xyz)
    if n == 0:
        return GroundFit(np.array([0.0, 0.0, 0.0]), np.zeros(0, bool), measured=False)
    cell = np.floor(xyz[:, :2] / GROUND_CELL).astype(np.int64)
    key = (cell[:, 0] + 100_000) * 200_003 + (cell[:, 1] + 100_000)
    uniq, inv = np.unique(key, return_inverse=True)
    floor = np.full(len(uniq), np.inf)
    np.minimum.at(floor, inv, xyz[:, 2])
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    near_floor = xyz[:, 2] - floor[inv] <= GROUND_BAND
    cand = near_floor & (r >= 3.0) & (r <= 40.0) & (xyz[:, 2] < 0.0)
    coef = np.array([0.0, 0.0, np.median(xyz[cand, 2]) if cand.any() else -1.73])
    fitted = False
    for tol in (0.5, 0.3, 0.15):
        res = xyz[:, 2] - (xyz[:, 0] * coef[0] + xyz[:, 1] * coef[1] + coef[2])
        use = cand & (np.abs(res) < tol)
        if use.sum() < GROUND_MIN_POINTS:
            break
        a = np.column_stack([xyz[use, 0], xyz[use, 1], np.ones(use.sum())])
        coef = np.linalg.lstsq(a, xyz[use, 2], rcond=None)[0]
        fitted = True
    if not fitted:
        return GroundFit(np.asarray(coef, np.float64), np.zeros(n, bool), measured=False)
    plane_floor = floor[inv] - (xyz[:, 0] * coef[0] + xyz[:, 1] * coef[1] + coef[2])
    mask = near_floor & (np.abs(plane_floor) <= 0.4)
    return GroundFit(np.asarray(coef, np.float64), mask)


def laser_elevations(elev_deg: np.ndarray, n: int = N_LASERS) -> np.ndarray:
    """The ``n`` laser elevations [deg] of a scan, ascending: the ``n`` tallest peaks of its
    elevation histogram (0.02 deg bins, peaks at least 0.1 deg apart)."""
    edges = np.arange(-30.0, 10.0001, 0.02)
    counts = np.histogram(elev_deg, edges)[0].astype(np.float64)
    width = 5  # bins either side: 0.1 deg
    padded = np.pad(counts, width)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * width + 1)
    peak = (counts > 0) & (counts >= windows.max(axis=1))
    idx = np.flatnonzero(peak)
    idx = np.sort(idx[np.argsort(counts[idx], kind="stable")[::-1][:n]])
    return 0.5 * (edges[idx] + edges[idx + 1])


def rings_of(points: np.ndarray) -> np.ndarray:
    """Laser index of every point (0 = top laser).

    KITTI's own scans are stored laser by laser, each laser's sweep starting at the
    same azimuth: when the azimuth wraps ~64 times in file order, the laser is read from
    the order. Otherwise (simulated scans are in firing order) each point takes the
    nearest of the scan's laser elevations (:func:`laser_elevations`).
    """
    xyz = points[:, :3]
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    wraps = np.flatnonzero(np.diff(az) < -np.pi)
    if N_LASERS - 1 <= len(wraps) <= N_LASERS + 1:
        count = np.zeros(len(az), np.int64)
        count[wraps + 1] = 1
        count = np.cumsum(count)
        ring = count - (az < az[0]).astype(np.int64)  # a laser's sweep: start..pi, -pi..start
        return np.clip(ring, 0, N_LASERS - 1)
    el = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    table = laser_elevations(el)
    if len(table) < 2:
        return np.zeros(len(el), np.int64)
    pos = np.clip(np.searchsorted(table, el), 1, len(table) - 1)
    nearest = np.where(el - table[pos - 1] < table[pos] - el, pos - 1, pos)
    return (len(table) - 1 - nearest).astype(np.int64)


def surface_thickness(xyz: np.ndarray) -> np.ndarray:
    """Thickness [m] of every vertical 1 m patch: the sd of its points along the patch normal.

    Patches are 1 m voxels (within 40 m) with at least 15 points whose smallest principal
    axis is within 15 deg of horizontal (a vertical surface) and which are planar
    (smallest eigenvalue below a tenth of the middle one).
    """
    xyz = np.asarray(xyz, np.float64)
    xyz = xyz[np.hypot(xyz[:, 0], xyz[:, 1]) <= 40.0]
    if len(xyz) == 0:
        return np.zeros(0)
    vox = np.floor(xyz / PATCH).astype(np.int64) + 1000
    key = (vox[:, 0] * 2003 + vox[:, 1]) * 2003 + vox[:, 2]
    order = np.argsort(key, kind="stable")
    key, pts = key[order], xyz[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    big = counts >= PATCH_MIN_POINTS
    if not big.any():
        return np.zeros(0)
    seg = np.repeat(np.arange(len(starts)), counts)
    sums = np.zeros((len(starts), 3))
    np.add.at(sums, seg, pts)
    mean = sums / counts[:, None]
    d = pts - mean[seg]
    cov = np.zeros((len(starts), 3, 3))
    np.add.at(cov, seg, d[:, :, None] * d[:, None, :])
    cov = cov[big] / counts[big, None, None]
    w, v = np.linalg.eigh(cov)  # ascending
    normal_z = np.abs(v[:, 2, 0])
    vertical = (normal_z < np.sin(np.radians(15.0))) & (w[:, 0] < 0.1 * w[:, 1])
    return np.sqrt(np.maximum(w[vertical, 0], 0.0))


def _robust_sd(x: np.ndarray) -> float:
    if len(x) < 20:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def _median(x: np.ndarray) -> float:
    return float(np.median(x)) if len(x) >= 20 else float("nan")


def scan_statistics(points: np.ndarray, rays_per_scan: int = RAYS_PER_SCAN) -> dict[str, Any]:
    """All per-scan statistics of one scan (definitions: docs/lidar_sim.md)."""
    pts = check_scan(points)
    xyz = pts[:, :3].astype(np.float64)
    inten = pts[:, 3].astype(np.float64)
    rng = np.linalg.norm(xyz, axis=1)
    r_xy = np.hypot(xyz[:, 0], xyz[:, 1])
    n = len(pts)
    ground = fit_ground(pts)
    g = ground.mask
    above = ground.height_above(xyz)
    ng = ~g
    elev = np.degrees(np.arctan2(xyz[:, 2], r_xy))
    ring = rings_of(pts)
    per_bin: dict[str, dict[str, float]] = {}
    for lo, hi in RANGE_BINS:
        in_bin = g & (r_xy >= lo) & (r_xy < hi)
        per_bin[f"{lo}-{hi}"] = {
            "ground_median_z": _median(xyz[in_bin, 2]),
            "ground_spread": _robust_sd(above[in_bin]),
            "ground_intensity_median": _median(inten[in_bin]),
        }
    thick = surface_thickness(xyz[ng])
    measured = ground.measured and n > 0
    nan = float("nan")
    return {
        "points": n,
        "no_return_share": 1.0 - n / float(rays_per_scan),
        "max_range": float(rng.max()) if n else 0.0,
        "share_beyond_60m": float(np.mean(rng > 60.0)) if n else 0.0,
        "ground_height": ground.height if measured else nan,
        "ground_tilt_deg": ground.tilt_deg if measured else nan,
        "ground_share": float(g.mean()) if measured else nan,
        "low_clutter_share": float(np.mean(ng & (above <= LOW_CLUTTER_HEIGHT)))
        if measured else nan,
        "high_share": float(np.mean(ng & (above > LOW_CLUTTER_HEIGHT))) if measured else nan,
        "patch_thickness_median": _median(thick) if len(thick) >= 20 else float("nan"),
        "patches": int(len(thick)),
        "intensity_median": _median(inten),
        "ground_intensity_median": _median(inten[g]),
        "object_intensity_median": _median(inten[ng]),
        "dark_share": float(np.mean(inten < DARK)) if n else 0.0,
        "bins": per_bin,
        "hist": {
            "range": np.histogram(rng, RANGE_EDGES)[0],
            "elevation": np.histogram(elev, ELEV_EDGES)[0],
            "ring": np.bincount(ring, minlength=N_LASERS)[:N_LASERS],
            "intensity": np.histogram(inten, INT_EDGES)[0],
            "intensity_ground": np.histogram(inten[g], INT_EDGES)[0],
            "intensity_objects": np.histogram(inten[ng], INT_EDGES)[0],
        },
    }


def aggregate(per_scan: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Scalars: median over scans (max range: the maximum); histograms: summed over scans,
    then normalised (per-ring counts: mean per scan)."""
    scans = list(per_scan)
    if not scans:
        raise InputError("no scans to summarise")
    out: dict[str, Any] = {"scans": len(scans)}
    for key in scans[0]:
        if key in ("bins", "hist"):
            continue
        values = np.array([s[key] for s in scans], np.float64)
        if key == "max_range":
            out[key] = float(values.max())
        elif key == "points":
            out[key] = float(values.mean())
        else:
            out[key] = float(np.nanmedian(values)) if np.isfinite(values).any() else None
    out["bins"] = {
        b: {k: _nanmedian([s["bins"][b][k] for s in scans]) for k in scans[0]["bins"][b]}
        for b in scans[0]["bins"]
    }
    hist: dict[str, list[float]] = {}
    for key in scans[0]["hist"]:
        total = np.sum([s["hist"][key] for s in scans], axis=0).astype(np.float64)
        if key == "ring":
            hist[key] = (total / len(scans)).tolist()
        else:
            hist[key] = (total / max(total.sum(), 1.0)).tolist()
    out["hist"] = hist
    return out


def _nanmedian(values: list[float]) -> float | None:
    v = np.asarray(values, np.float64)
    return float(np.nanmedian(v)) if np.isfinite(v).any() else None


def scan_files(path: str | Path) -> list[Path]:
    """The ``.bin`` scans under ``path``, sorted: a folder of ``.bin`` files, a KITTI raw
    drive (``velodyne_points/data/``) or a KITTI tracking / simulated root
    (``[training/]velodyne/SSSS/``).

    Raises:
        InputError: the folder does not exist or holds no scans.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    for candidate in (root, root / "velodyne_points" / "data", root / "data"):
        files = sorted(candidate.glob("*.bin"))
        if files:
            return files
    for velodyne in (root / "training" / "velodyne", root / "velodyne"):
        if velodyne.is_dir():
            files = sorted(velodyne.glob("*/*.bin"))
            if files:
                return files
    raise InputError(f"{root}: no .bin scans (looked for *.bin, velodyne_points/data/*.bin, "
                     "[training/]velodyne/SSSS/*.bin)")


def pick_evenly(files: Sequence[Path], limit: int | None) -> list[Path]:
    """At most ``limit`` files spread evenly over ``files`` (all when ``limit`` is None)."""
    if limit is None or len(files) <= limit:
        return list(files)
    idx = np.unique(np.linspace(0, len(files) - 1, limit).round().astype(int))
    return [files[i] for i in idx]


def summarise(path: str | Path, max_scans: int | None = None,
              rays_per_scan: int = RAYS_PER_SCAN, progress: bool = False) -> dict[str, Any]:
    """Read the scans under ``path`` (see :func:`scan_files`) and aggregate their statistics.

    Truncated or non-finite ``.bin`` files raise :class:`flowmot.errors.KittiFormatError`
    naming the file.
    """
    from tqdm import tqdm

    from flowmot.kitti.velodyne import read_velodyne

    files = pick_evenly(scan_files(path), max_scans)
    per_scan, skipped = [], []
    for f in tqdm(files, desc=f"scan-stats {Path(path).name}", disable=not progress):
        points = read_velodyne(f)
        check_scan_values(points, f, rays_per_scan)
        if len(points) < MIN_SCAN_POINTS:
            skipped.append((f, len(points)))
            continue
        per_scan.append(scan_statistics(points, rays_per_scan))
    if not per_scan:
        first, count = skipped[0]
        raise InputError(f"none of its {len(files)} scans holds {MIN_SCAN_POINTS} points or "
                         f"more (e.g. {first}: {count}); nothing to summarise", path)
    if skipped:
        warnings.warn(f"{path}: {len(skipped)} of {len(files)} scans skipped, fewer than "
                      f"{MIN_SCAN_POINTS} points (first: {skipped[0][0]}, "
                      f"{skipped[0][1]} points)", FlowMOTWarning, stacklevel=2)
    out = aggregate(per_scan)
    out["skipped_scans"] = len(skipped)
    out["path"] = str(path)
    return out


def check_scan_values(points: np.ndarray, path: Path, rays_per_scan: int) -> None:
    """Refuse intensities outside [0, 1] and more points than rays a revolution.

    Raises:
        KittiFormatError: an intensity outside [0, 1] (a scan scaled to 0-255, say).
        InputError: ``--rays-per-scan`` below the scan's point count.
    """
    from flowmot.errors import KittiFormatError

    intensity = points[:, 3]
    bad = np.flatnonzero((intensity < 0.0) | (intensity > 1.0))
    if len(bad):
        raise KittiFormatError(f"intensity {float(intensity[bad[0]]):g} of point {int(bad[0])} "
                               f"lies outside [0, 1] ({len(bad)} points); KITTI stores "
                               "reflectance in [0, 1] (divide a 0-255 scan by 255)", path)
    if len(points) > rays_per_scan:
        raise InputError(f"--rays-per-scan {rays_per_scan} is below the {len(points)} points "
                         f"of {path}: give the rays the sensor fires a revolution "
                         f"(HDL-64E: {RAYS_PER_SCAN})")


# Rows of the printed table: (label, key path, format).
TABLE_ROWS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("scans", ("scans",), "{:.0f}"),
    (f"files skipped (< {MIN_SCAN_POINTS} points)", ("skipped_scans",), "{:.0f}"),
    ("points per scan", ("points",), "{:,.0f}"),
    ("rays with no return", ("no_return_share",), "{:.3f}"),
    ("max range seen [m]", ("max_range",), "{:.1f}"),
    ("share of points beyond 60 m", ("share_beyond_60m",), "{:.4f}"),
    ("ground plane height [m]", ("ground_height",), "{:.3f}"),
    ("ground plane tilt [deg]", ("ground_tilt_deg",), "{:.2f}"),
    *((f"ground median z {b[0]}-{b[1]} m", ("bins", f"{b[0]}-{b[1]}", "ground_median_z"), "{:.2f}")
      for b in RANGE_BINS),
    *((f"ground spread {b[0]}-{b[1]} m [cm]", ("bins", f"{b[0]}-{b[1]}", "ground_spread"), "{:.1%}")
      for b in RANGE_BINS),
    ("vertical patch thickness [cm]", ("patch_thickness_median",), "{:.1%}"),
    ("ground share", ("ground_share",), "{:.3f}"),
    ("low non-ground clutter share", ("low_clutter_share",), "{:.3f}"),
    ("high (> 2.5 m) share", ("high_share",), "{:.3f}"),
    ("intensity median", ("intensity_median",), "{:.3f}"),
    ("ground intensity median", ("ground_intensity_median",), "{:.3f}"),
    *((f"ground intensity median {b[0]}-{b[1]} m", ("bins", f"{b[0]}-{b[1]}",
                                          "ground_intensity_median"), "{:.3f}")
      for b in RANGE_BINS),
    ("object intensity median", ("object_intensity_median",), "{:.3f}"),
    ("points with intensity < 0.02", ("dark_share",), "{:.3f}"),
)


def _lookup(summary: dict[str, Any], keys: tuple[str, ...]) -> Any:
    value: Any = summary
    for k in keys:
        value = value.get(k) if isinstance(value, dict) else None
    return value


def format_table(summaries: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """A Markdown table, one column per summary (metres shown as cm where marked)."""
    lines = ["| statistic | " + " | ".join(names) + " |",
             "| --- |" + " ---: |" * len(names)]
    for label, keys, fmt in TABLE_ROWS:
        cells = []
        for s in summaries:
            v = _lookup(s, keys)
            if v is None or (isinstance(v, float) and not np.isfinite(v)):
                cells.append("-")
            elif fmt == "{:.1%}":  # a length in metres shown in cm
                cells.append(f"{100 * v:.1f}")
            else:
                cells.append(fmt.format(v))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_comparison(summaries: Sequence[dict[str, Any]], names: Sequence[str],
                    path: str | Path) -> Path:
    """One PNG: range, elevation, per-ring and intensity (all / ground / objects) histograms
    and ground spread per range bin, the inputs overlaid in each panel (side by side)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flowmot.viz import save_figure

    fig, axes = plt.subplots(2, 4, figsize=(18, 7.5))
    colours = ["black"] + [f"C{k}" for k in range(1, 10)]  # the reference in black
    centres = {
        "range": 0.5 * (RANGE_EDGES[1:] + RANGE_EDGES[:-1]),
        "elevation": 0.5 * (ELEV_EDGES[1:] + ELEV_EDGES[:-1]),
        "intensity": 0.5 * (INT_EDGES[1:] + INT_EDGES[:-1]),  # 0, 0.01, ..., 1
    }
    panels = [
        (axes[0, 0], "range", "range", "range [m]", "share of points / 0.5 m", True),
        (axes[0, 1], "elevation", "elevation", "elevation [deg]", "share / 0.1 deg", False),
        (axes[0, 2], "ring", None, "laser (0 = top)", "points per scan", False),
        (axes[1, 0], "intensity", "intensity", "intensity", "share / 0.01", True),
        (axes[1, 1], "intensity_ground", "intensity", "ground intensity", "share / 0.01", True),
        (axes[1, 2], "intensity_objects", "intensity", "non-ground intensity",
         "share / 0.01", True),
    ]
    for ax, key, xs, xlabel, ylabel, log in panels:
        for s, name, col in zip(summaries, names, colours, strict=False):
            y = np.asarray(s["hist"][key])
            x = np.arange(len(y)) if xs is None else centres[xs]
            ax.step(x, y, where="mid", color=col, lw=1.0, label=name)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        ax.legend(fontsize=8)
    bins = [f"{lo}-{hi}" for lo, hi in RANGE_BINS]
    mids = [0.5 * (lo + hi) for lo, hi in RANGE_BINS]
    for key, ax, ylabel, scale in (("ground_spread", axes[0, 3], "ground spread [cm]", 100),
                                   ("ground_median_z", axes[1, 3], "ground median z [m]", 1)):
        for s, name, col in zip(summaries, names, colours, strict=False):
            y = [_lookup(s, ("bins", b, key)) for b in bins]
            y = [np.nan if v is None else scale * v for v in y]
            ax.plot(mids, y, "o-", color=col, label=name)
        ax.set_xlabel("ground range [m]")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
    fig.suptitle("scan statistics (docs/lidar_sim.md)")
    fig.tight_layout()
    return save_figure(fig, path)
