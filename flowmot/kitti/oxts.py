"""KITTI ``oxts/SSSS.txt`` GPS/IMU records and ego poses.

One space-separated line per frame, 30 fields (:data:`OXTS_FIELDS`): latitude
and longitude (degrees), altitude (m), roll, pitch, yaw (rad; yaw 0 = east,
counter-clockwise positive), velocities, accelerations, angular rates,
accuracies, and 5 integer status fields (navstat .. orimode).

Poses follow the KITTI devkit's convention (``convertOxtsToPose``): a
Mercator projection whose scale ``s = cos(lat_0)`` comes from the **first
frame's** latitude,

    x = s * R_earth * lon * pi / 180,   y = s * R_earth * ln(tan((90 + lat) * pi / 360)),
    z = alt,   R = Rz(yaw) @ Ry(pitch) @ Rx(roll),

with ``R_earth = 6378137 m``. The world frame is east-north-up with its
origin at the first frame's IMU position (translations are relative to it,
rotations are absolute, as pykitti does), so the relative motion between any
two frames is the devkit's.
"""

from __future__ import annotations

import numpy as np

from flowmot.errors import InputError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import PathLike, check_columns, data_lines, read_lines, to_float, to_int
from flowmot.kitti.calib import Calib

OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)  # fmt: skip
OXTS_COLUMNS = len(OXTS_FIELDS)
INTEGER_FIELDS = 5  # the last 5 fields are integers
EARTH_RADIUS = 6378137.0  # metres, as the KITTI devkit


def read_oxts(path: PathLike) -> np.ndarray:
    """Read an oxts file as an ``(F, 30)`` float64 array (one row a frame).

    Raises:
        KittiFormatError: missing file, not 30 columns, a non-number or
            non-finite value, a non-integer status field (path:line).
    """
    rows = []
    for number, text in data_lines(read_lines(path, "oxts")):
        tokens = text.split()
        check_columns(tokens, (OXTS_COLUMNS,), path, number)
        floats = [
            to_float(t, n, path, number) for t, n in zip(tokens[:25], OXTS_FIELDS[:25], strict=True)
        ]
        ints = [
            to_int(t, n, path, number) for t, n in zip(tokens[25:], OXTS_FIELDS[25:], strict=True)
        ]
        rows.append(floats + ints)
    return np.array(rows, dtype=np.float64).reshape(-1, OXTS_COLUMNS)


def _check_oxts(oxts: np.ndarray) -> np.ndarray:
    oxts = np.asarray(oxts, dtype=np.float64)
    if oxts.ndim != 2 or oxts.shape[1] != OXTS_COLUMNS:
        raise InputError(f"oxts: expected an (F, {OXTS_COLUMNS}) array, got shape {oxts.shape}")
    if not np.isfinite(oxts).all():
        raise InputError("oxts contains NaN or inf")
    return oxts


def format_oxts(oxts: np.ndarray) -> str:
    """Oxts text: floats with ``repr`` precision (exact round trip), ints as ints."""
    oxts = _check_oxts(oxts)
    status = oxts[:, 25:]
    if (status != np.round(status)).any():
        raise InputError("oxts status fields (navstat .. orimode) must be integers")
    lines = []
    for row in oxts:
        floats = " ".join(repr(float(v) + 0.0) for v in row[:25])
        ints = " ".join(str(int(v)) for v in row[25:])
        lines.append(f"{floats} {ints}\n")
    return "".join(lines)


def write_oxts(path: PathLike, oxts: np.ndarray) -> None:
    """Write ``(F, 30)`` oxts records, atomically."""
    atomic_write_text(path, format_oxts(oxts))


def _rotation_rpy(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` as ``(F, 3, 3)``."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))  # fmt: skip
    r = np.empty(roll.shape + (3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = -sp, cp * sr, cp * cr
    return r


def _mercator(lat: np.ndarray, lon: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    x = scale * EARTH_RADIUS * np.deg2rad(lon)
    y = scale * EARTH_RADIUS * np.log(np.tan(np.deg2rad(90.0 + lat) / 2))
    return x, y


def oxts_to_poses(oxts: np.ndarray) -> np.ndarray:
    """World-from-IMU poses ``(F, 4, 4)`` (east-north-up, origin at frame 0's IMU)."""
    oxts = _check_oxts(oxts)
    poses = np.tile(np.eye(4), (len(oxts), 1, 1))
    if len(oxts) == 0:
        return poses
    scale = np.cos(np.deg2rad(oxts[0, 0]))
    x, y = _mercator(oxts[:, 0], oxts[:, 1], scale)
    translation = np.stack([x, y, oxts[:, 2]], axis=1)
    poses[:, :3, :3] = _rotation_rpy(oxts[:, 3], oxts[:, 4], oxts[:, 5])
    poses[:, :3, 3] = translation - translation[0]
    return poses


def poses_to_oxts(
    poses: np.ndarray, origin_lat_lon_alt: tuple[float, float, float], hz: float | None = None
) -> np.ndarray:
    """Oxts records ``(F, 30)`` whose :func:`oxts_to_poses` gives back ``poses``.

    The inverse of :func:`oxts_to_poses`, for simulators that write ego poses.

    Args:
        poses: world-from-IMU ``(F, 4, 4)``, world east-north-up (x east, y
            north, z up), rotations proper (det +1).
        origin_lat_lon_alt: latitude, longitude (degrees) and altitude (m) of
            the **first pose**. Exact round trip when ``poses[0]`` has zero
            translation; otherwise translations come back relative to it.
        hz: frame rate; when given, velocities ``vn, ve, vu, vf, vl`` are filled
            from finite differences (forward, the last frame repeats), else 0.

    Returns:
        ``(F, 30)`` float64; accelerations, angular rates and accuracies 0,
        status fields ``navstat=4 numsats=10 posmode=velmode=orimode=5``
        (placeholders, not measurements).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise InputError(f"poses: expected an (F, 4, 4) array, got shape {poses.shape}")
    lat0, lon0, alt0 = (float(v) for v in origin_lat_lon_alt)
    if not -85.0 < lat0 < 85.0:
        raise InputError(f"origin latitude {lat0} is outside the Mercator range (-85, 85)")
    out = np.zeros((len(poses), OXTS_COLUMNS))
    if len(poses) == 0:
        return out
    scale = np.cos(np.deg2rad(lat0))
    x0, y0 = _mercator(np.array([lat0]), np.array([lon0]), scale)
    relative = poses[:, :3, 3] - poses[0, :3, 3]
    x = x0[0] + relative[:, 0]
    y = y0[0] + relative[:, 1]
    out[:, 1] = np.rad2deg(x / (scale * EARTH_RADIUS))
    out[:, 0] = np.rad2deg(2 * np.arctan(np.exp(y / (scale * EARTH_RADIUS)))) - 90.0
    out[:, 2] = alt0 + relative[:, 2]
    rotation = poses[:, :3, :3]
    out[:, 3] = np.arctan2(rotation[:, 2, 1], rotation[:, 2, 2])
    out[:, 4] = np.arcsin(np.clip(-rotation[:, 2, 0], -1.0, 1.0))
    out[:, 5] = np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0])
    if hz is not None and len(poses) > 1:
        velocity = np.diff(poses[:, :3, 3], axis=0) * float(hz)
        velocity = np.concatenate([velocity, velocity[-1:]], axis=0)  # world frame
        body = np.einsum("fji,fj->fi", rotation, velocity)  # IMU frame: x forward, y left
        out[:, 6], out[:, 7], out[:, 10] = velocity[:, 1], velocity[:, 0], velocity[:, 2]
        out[:, 8], out[:, 9] = body[:, 0], body[:, 1]
    out[:, 25:] = [4, 10, 5, 5, 5]
    return out


def oxts_to_lidar_poses(oxts: np.ndarray, calib: Calib) -> np.ndarray:
    """World-from-LiDAR poses ``(F, 4, 4)``: ``T_world_imu @ inv(Tr_imu_velo)``."""
    return oxts_to_poses(oxts) @ np.linalg.inv(calib.imu_to_velo)


def lidar_poses_to_imu_poses(poses_world_lidar: np.ndarray, calib: Calib) -> np.ndarray:
    """World-from-IMU poses of world-from-LiDAR ones (for :func:`poses_to_oxts`)."""
    return np.asarray(poses_world_lidar, dtype=np.float64) @ calib.imu_to_velo


def relative_pose(poses: np.ndarray, source: int, target: int) -> np.ndarray:
    """4x4 mapping frame ``source`` coordinates into frame ``target`` coordinates."""
    poses = np.asarray(poses, dtype=np.float64)
    return np.linalg.inv(poses[target]) @ poses[source]
