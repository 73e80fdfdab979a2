"""KITTI ``velodyne/SSSS/FFFFFF.bin`` point clouds.

A ``.bin`` is headerless little-endian float32, 4 values a point: x, y, z in
the LiDAR frame (metres) and reflectance in [0, 1]. 16 bytes a point, so a
file whose size is not a multiple of 16 is truncated or not a point cloud.
"""

from __future__ import annotations

import os
import stat

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_open
from flowmot.kitti._text import PathLike

POINT_DTYPE = np.dtype("<f4")
POINT_BYTES = 4 * POINT_DTYPE.itemsize
#: [m] no LiDAR measures beyond this; a larger (finite) coordinate, e.g. 3e38, is a corrupt
#: file, and would overflow squared distances downstream (cKDTree: "data must be finite").
MAX_ABS_COORDINATE_M = 1.0e4


def read_velodyne(path: PathLike) -> np.ndarray:
    """Read a ``.bin`` scan as an ``(N, 4)`` float32 array (x, y, z, reflectance).

    Raises:
        KittiFormatError: the file is missing, its size is not a multiple of
            16 bytes, or it holds NaN/inf values or a coordinate beyond
            :data:`MAX_ABS_COORDINATE_M`.
    """
    try:
        info = os.stat(path)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(path)
        size = info.st_size
        if size % POINT_BYTES:
            raise KittiFormatError(
                f"size {size} bytes is not a multiple of {POINT_BYTES} "
                "(x, y, z, reflectance as float32)",
                path,
            )
        data = np.fromfile(path, dtype=POINT_DTYPE)
    except FileNotFoundError:
        raise KittiFormatError("velodyne file not found", path) from None
    except IsADirectoryError:
        raise KittiFormatError("expected a velodyne .bin file, found a folder", path) from None
    except OSError as error:
        raise KittiFormatError(f"cannot read velodyne file: {error.strerror}", path) from None
    points = data.reshape(-1, 4).astype(np.float32, copy=False)
    if len(data) and -MAX_ABS_COORDINATE_M <= data.min() and data.max() <= MAX_ABS_COORDINATE_M:
        return points  # every value in range, reflectance too (NaN fails): the fast check
    if not np.isfinite(points.sum(dtype=np.float64)):  # fast check: NaN/inf poison the sum
        finite = np.isfinite(points).all(axis=1)
        if finite.all():
            return points  # only the sum overflowed
        index = int(np.flatnonzero(~finite)[0])
        raise KittiFormatError(
            f"point {index} has a non-finite value {points[index].tolist()}", path
        )
    check_coordinates(points[:, :3], path)
    return points


def check_coordinates(xyz: np.ndarray, path: PathLike, what: str = "point") -> None:
    """Raise unless every row of ``xyz`` lies within :data:`MAX_ABS_COORDINATE_M` (finite).

    Raises:
        KittiFormatError: naming ``path``, the first bad row and its value.
    """
    bad = ~(np.abs(xyz) <= MAX_ABS_COORDINATE_M).all(axis=1)  # NaN compares False: bad too
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        raise KittiFormatError(
            f"{what} {index} has a coordinate that is not finite or beyond "
            f"{MAX_ABS_COORDINATE_M:g} m: {np.asarray(xyz[index]).tolist()}", path
        )


def write_velodyne(path: PathLike, points: np.ndarray) -> None:
    """Write ``(N, 4)`` points (or ``(N, 3)``, reflectance 0) as a ``.bin``, atomically."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] not in (3, 4):
        raise InputError(f"points: expected an (N, 4) or (N, 3) array, got shape {points.shape}")
    if points.shape[1] == 3:
        points = np.concatenate([points, np.zeros((len(points), 1), points.dtype)], axis=1)
    data = np.ascontiguousarray(points, dtype=POINT_DTYPE)
    if not np.isfinite(data).all():
        raise InputError(f"points for {path} contain NaN or inf")
    with atomic_open(path, "wb") as handle:
        handle.write(data.tobytes())
