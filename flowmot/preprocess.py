"""Scene preprocessing of FlowMOT (paper §III-A): expanded field of view and ground label.

The evaluation only scores objects inside the camera's field of view, so the
tracker crops the 360° scan to it — but **expanded by a margin**: an object
that leaves the view between two frames still has points in the wider crop,
so the scene-flow network sees where those points went instead of
hallucinating a match for them, and births/deaths at the image edge are
predicted from real motion (the paper's Fig. 3).

The paper labels the ground with a learned segmenter (RandLA-Net); we use
Patchwork++ (Lee et al., RA-L 2022; ``pypatchworkpp``: concentric-zone plane fits
that follow slopes and curbs, no weights) by default, with a single RANSAC plane as
the alternative (``method="ransac"``; both measured in docs/flow.md). One entry
point, :func:`ground_mask`. Ground points are **labelled, never deleted**: the
detector may want them.
"""

from __future__ import annotations

import os
import sys

import numpy as np

#: Half of the KITTI colour camera's horizontal field of view, degrees
#: (atan(632.4 / 721.5) for cx = 609.6 px in a 1242 px image).
KITTI_HALF_FOV_DEG = 41.2
#: Default widening of the field of view on each side, degrees.
DEFAULT_FOV_MARGIN_DEG = 10.0
#: Points FlowNet3D samples from each flow-input cloud, as FlowMOT does (the paper's
#: experimental protocol).
FLOW_SAMPLE_POINTS = 6000


def camera_half_fov_deg(calib) -> float:
    """Horizontal half field of view of camera 2, degrees, from ``calib.P2`` and its image size.

    Takes the wider side of the principal point, so the crop covers the whole image.
    """
    fx, cx = float(calib.P2[0, 0]), float(calib.P2[0, 2])
    width = float(getattr(calib, "image_size", (1242, 375))[0])
    return float(np.degrees(np.arctan(max(cx, width - cx) / fx)))


def expanded_fov_mask(
    points_lidar: np.ndarray,
    half_fov_deg: float = KITTI_HALF_FOV_DEG,
    margin_deg: float = DEFAULT_FOV_MARGIN_DEG,
) -> np.ndarray:
    """Mask of LiDAR-frame points within the forward field of view widened by ``margin_deg``.

    The camera sits 0.27 m ahead of the LiDAR, which the angular margin easily
    absorbs, so the test is done on azimuth about the LiDAR origin.

    Args:
        points_lidar: ``(N, >=3)`` points, LiDAR frame (x forward, y left).
        half_fov_deg: half of the camera's horizontal field of view.
        margin_deg: widening on each side (0 gives the plain camera view).
    """
    points_lidar = np.asarray(points_lidar)
    if len(points_lidar) == 0:
        return np.zeros(0, dtype=bool)
    limit = np.radians(min(half_fov_deg + margin_deg, 180.0))
    if limit >= np.pi:
        return np.isfinite(points_lidar[:, :3]).all(axis=1)
    x, y = points_lidar[:, 0], points_lidar[:, 1]
    with np.errstate(invalid="ignore", over="ignore"):
        if limit < np.pi / 2:
            # |azimuth| <= limit  <=>  |y| <= tan(limit) x: no arctan2, no hypot (4x faster
            # on a scan than the azimuth); float64 factor, so float32 scans compare in float64.
            inside = np.abs(y) <= np.float64(np.tan(limit)) * x
        else:  # a view past the sides: x >= cos(limit) |(x, y)|
            inside = x >= np.cos(limit) * np.hypot(x, y)
    # NaN/inf rows compare False.
    return inside & np.isfinite(points_lidar[:, 2])


def fit_ground_plane_ransac(
    points: np.ndarray,
    seed: int = 0,
    iterations: int = 100,
    inlier_distance: float = 0.15,
    max_tilt_deg: float = 15.0,
    sample_size: int = 4000,
) -> np.ndarray | None:
    """Fit the ground plane ``n·p + d = 0`` (unit ``n`` with n_z > 0) by RANSAC.

    Candidate planes come from random point triplets (all iterations at once,
    vectorised); those tilted more than ``max_tilt_deg`` from horizontal are
    rejected; the best is refined by least squares on its inliers. Returns
    ``[nx, ny, nz, d]`` or None when no plane is found.
    """
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if len(xyz) < 3:
        return None
    rng = np.random.default_rng(seed)
    # The ground is low: draw candidates from the lower half of the cloud.
    low = xyz[xyz[:, 2] <= np.median(xyz[:, 2])]
    if len(low) < 3:
        low = xyz
    subsample = xyz[rng.choice(len(xyz), size=min(sample_size, len(xyz)), replace=False)]
    triplets = low[rng.integers(0, len(low), size=(iterations, 3))]
    normals = np.cross(triplets[:, 1] - triplets[:, 0], triplets[:, 2] - triplets[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    if not ok.any():
        return None
    normals = normals[ok] / norms[ok, None]
    normals *= np.sign(normals[:, 2:3] + 1e-12)
    offsets = -(normals * triplets[ok, 0]).sum(axis=1)
    level = normals[:, 2] >= np.cos(np.radians(max_tilt_deg))
    if not level.any():
        return None
    normals, offsets = normals[level], offsets[level]
    distances = subsample @ normals.T  # in place from here: the largest array of the fit
    distances += offsets
    np.abs(distances, out=distances)
    best = int(np.argmax(np.count_nonzero(distances < inlier_distance, axis=0)))
    inliers = xyz[np.abs(xyz @ normals[best] + offsets[best]) < inlier_distance]
    if len(inliers) < 3:
        return np.append(normals[best], offsets[best])
    centroid = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centroid, full_matrices=False)
    normal = vt[-1] * np.sign(vt[-1][2] + 1e-12)
    if normal[2] < np.cos(np.radians(max_tilt_deg)):
        normal = normals[best]
    return np.append(normal, -normal @ centroid)


def ground_mask_ransac(
    points: np.ndarray, seed: int = 0, inlier_distance: float = 0.15, **kwargs
) -> np.ndarray:
    """Label ground points: within ``inlier_distance`` of the RANSAC plane, or below it.

    Returns an all-False mask for empty clouds or when no plane is found.
    """
    xyz = np.asarray(points, dtype=np.float64)
    mask = np.zeros(len(xyz), dtype=bool)
    if len(xyz) == 0:
        return mask
    plane = fit_ground_plane_ransac(xyz, seed=seed, inlier_distance=inlier_distance, **kwargs)
    if plane is None:
        return mask
    signed = xyz[:, :3] @ plane[:3] + plane[3]
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(signed, nan=np.inf) < inlier_distance


#: Ground segmenters of :func:`ground_mask`; the first is the default.
GROUND_METHODS = ("patchwork", "ransac")
#: KITTI's HDL-64E sits 1.73 m above the road (the fallback sensor height).
DEFAULT_SENSOR_HEIGHT = 1.73


#: Patchwork++'s plane-distance threshold [m]. Its default (0.125) labels 14 % of object
#: points ground on simulated roots; 0.05 labels 4.5 % and fits the ground better (IoU 95.3 %
#: vs 91.4 %, RANSAC 95.1 %), see docs/flow.md.
PATCHWORK_TH_DIST = 0.05


#: Points (every k-th of the scan) the sensor-height plane of :func:`estimate_sensor_height`
#: is fitted on, and the points that score each RANSAC candidate. The height only seeds
#: Patchwork++'s lowest-point search and elevation tests: on the 40 KITTI raw sample scans
#: and 40 simulated ones (two-way, highway), 2,000 of the ~30 k in view move it by at most
#: 0.06 m from a fit on 8,000 (scoring 4,000) and change no ground label in view, at 40 % of
#: the cost (1.2 vs 2.9 ms a scan on one core); 1,500 changed 1,799 labels of one real scan.
#: On whole real scans (~113 k points) 2 of the 40 change 1.7 and 2.0 % of their labels:
#: Patchwork++'s labels jump at some heights, a few centimetres apart.
HEIGHT_FIT_POINTS = 2000


def _patchwork(sensor_height: float):
    """A fresh Patchwork++ segmenter (fresh because it keeps a history of past scans, which
    would make one scan's labels depend on the scans before it). Its C++ constructor
    prints a banner on stdout, silenced so that CLI output stays clean."""
    import pypatchworkpp

    params = pypatchworkpp.Parameters()
    params.verbose = False
    params.enable_RNR = False  # reflectance-based noise removal: xyz only here
    params.sensor_height = sensor_height
    params.th_dist = PATCHWORK_TH_DIST
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            return pypatchworkpp.patchworkpp(params)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def estimate_sensor_height(xyz: np.ndarray) -> float:
    """Height of the sensor above the road [m]: the distance from the origin of a RANSAC
    ground plane fitted on every k-th of the finite ``(N, 3)`` LiDAR-frame points
    (:data:`HEIGHT_FIT_POINTS`: the plane of a scan needs no more); outside 0.2-5 m, or with
    no plane, :data:`DEFAULT_SENSOR_HEIGHT`."""
    plane = fit_ground_plane_ransac(xyz[:: max(1, len(xyz) // HEIGHT_FIT_POINTS)],
                                    sample_size=HEIGHT_FIT_POINTS)
    height = DEFAULT_SENSOR_HEIGHT if plane is None else float(plane[3])
    return height if 0.2 <= height <= 5.0 else DEFAULT_SENSOR_HEIGHT


def ground_mask_patchwork(points: np.ndarray, sensor_height: float | None = None) -> np.ndarray:
    """Label ground points with Patchwork++ (``pypatchworkpp``).

    ``sensor_height`` (m above the road) seeds Patchwork++'s lowest-point search; None
    takes it from :func:`estimate_sensor_height`, so the same call serves sensors at any
    mounting height. Non-finite rows are never ground.
    """
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    mask = np.zeros(len(xyz), dtype=bool)
    finite = None  # None: every row (the fast check: NaN/inf would poison the sum)
    if not np.isfinite(xyz.sum()):
        finite = np.flatnonzero(np.isfinite(xyz).all(axis=1))
        xyz = xyz[finite]
    if len(xyz) < 3:
        return mask
    if sensor_height is None:
        sensor_height = estimate_sensor_height(xyz)
    segmenter = _patchwork(round(float(sensor_height), 2))
    segmenter.estimateGround(np.ascontiguousarray(xyz))
    ground = np.asarray(segmenter.getGroundIndices(), dtype=np.int64)
    mask[ground if finite is None else finite[ground]] = True
    return mask


def ground_mask(points: np.ndarray, method: str = "patchwork", seed: int = 0) -> np.ndarray:
    """Ground label of every point, by ``method`` (one of :data:`GROUND_METHODS`).

    ``patchwork`` (default): :func:`ground_mask_patchwork`; ``ransac``:
    :func:`ground_mask_ransac` (``seed`` applies to it). Empty clouds give an empty mask.
    """
    if method not in GROUND_METHODS:
        from flowmot.errors import InputError
        raise InputError(f"unknown ground method {method!r}; choose from {GROUND_METHODS}")
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    if method == "ransac":
        return ground_mask_ransac(points, seed=seed)
    return ground_mask_patchwork(points)


def flow_input_points(
    points_lidar: np.ndarray,
    half_fov_deg: float = KITTI_HALF_FOV_DEG,
    margin_deg: float = DEFAULT_FOV_MARGIN_DEG,
    seed: int = 0,
    ground: str = "patchwork",
) -> np.ndarray:
    """The points FlowMOT estimates flow on: non-ground xyz inside the expanded field of view.

    One function so that the tracker, the flow cache and the pictures all see
    the same clouds (the cache checks a digest of them).
    """
    points_lidar = np.asarray(points_lidar)
    # Crop first, then convert: the cast touches the ~30 % of the scan in view only.
    xyz = points_lidar[expanded_fov_mask(points_lidar, half_fov_deg, margin_deg), :3]
    xyz = xyz.astype(np.float64)
    return xyz[~ground_mask(xyz, method=ground, seed=seed)]
