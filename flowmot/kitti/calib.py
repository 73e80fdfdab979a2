"""KITTI calibration files and the LiDAR <-> camera <-> image transforms.

Frames (all right-handed, metres):

* **LiDAR** (Velodyne): x forward, y left, z up. The frame of the whole code base.
* **reference camera** (cam0): ``x_ref = Tr_velo_cam @ [x_lidar; 1]``.
* **rectified camera**: ``x_cam = R_rect @ x_ref``; x right, y down, z forward.
  KITTI labels, AB3DMOT detections and tracking results live here; in this
  package "camera frame" (``_cam``) always means the *rectified* camera frame.
* **image** of camera 2: ``[u, v, 1] ~ P2 @ [x_cam; 1]`` (pixels, 0-based).

Two spellings of the same file exist, and :func:`read_calib` reads both:

* tracking benchmark: ``P0:`` .. ``P3:``, then ``R_rect``, ``Tr_velo_cam``,
  ``Tr_imu_velo`` **without colons**;
* object benchmark (and AB3DMOT's converted files): ``R0_rect:``,
  ``Tr_velo_to_cam:``, ``Tr_imu_to_velo:``.

:func:`write_calib` writes the tracking spelling, as ``training/calib/SSSS.txt``
of real KITTI tracking has it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import PathLike, data_lines, read_lines, to_float

DEFAULT_IMAGE_SIZE = (1242, 375)  # (width, height) of KITTI's image_02, pixels

# canonical key -> (accepted spellings, number of values)
_KEYS: dict[str, tuple[tuple[str, ...], int]] = {
    "P0": (("P0",), 12),
    "P1": (("P1",), 12),
    "P2": (("P2",), 12),
    "P3": (("P3",), 12),
    "R_rect": (("R_rect", "R0_rect"), 9),
    "Tr_velo_cam": (("Tr_velo_cam", "Tr_velo_to_cam"), 12),
    "Tr_imu_velo": (("Tr_imu_velo", "Tr_imu_to_velo"), 12),
}
_SPELLING_TO_KEY = {spelling: key for key, (names, _) in _KEYS.items() for spelling in names}


def _to_4x4(matrix: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    rows, cols = matrix.shape
    out[:rows, :cols] = matrix
    return out


def _homogeneous(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 3:
        raise InputError(f"{name}: expected an (N, 3) array, got shape {points.shape}")
    return np.concatenate([points[:, :3], np.ones((len(points), 1))], axis=1)


@dataclass(eq=False)
class Calib:
    """One sequence's calibration (float64 matrices, KITTI names).

    Attributes:
        P2: 3x4 projection of camera 2 (rectified camera frame -> image_02 pixels).
        R_rect: 3x3 rectifying rotation (reference camera -> rectified camera).
        Tr_velo_cam: 3x4 rigid transform LiDAR -> reference camera.
        Tr_imu_velo: 3x4 rigid transform IMU -> LiDAR, or None if the file lacks it.
        P0, P1, P3: the other projections, or None.
        image_size: (width, height) of image_02 in pixels; not stored in
            KITTI calib files, so readers take it as an argument.
    """

    P2: np.ndarray
    R_rect: np.ndarray
    Tr_velo_cam: np.ndarray
    Tr_imu_velo: np.ndarray | None = None
    P0: np.ndarray | None = None
    P1: np.ndarray | None = None
    P3: np.ndarray | None = None
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE

    def __post_init__(self) -> None:
        shapes = {
            "P0": (3, 4),
            "P1": (3, 4),
            "P2": (3, 4),
            "P3": (3, 4),
            "R_rect": (3, 3),
            "Tr_velo_cam": (3, 4),
            "Tr_imu_velo": (3, 4),
        }
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value is None:
                continue
            value = np.array(value, dtype=np.float64)
            if value.shape == (4, 4) and name.startswith("Tr"):
                value = value[:3]
            if value.shape != shape:
                raise InputError(f"Calib.{name}: expected shape {shape}, got {value.shape}")
            if not np.isfinite(value).all():
                raise InputError(f"Calib.{name} has a non-finite value")
            setattr(self, name, value)
        width, height = (int(v) for v in self.image_size)
        if width <= 0 or height <= 0:
            raise InputError(f"Calib.image_size must be positive, got {self.image_size}")
        self.image_size = (width, height)
        if abs(np.linalg.det(self.velo_to_cam[:3, :3])) < 1e-9:
            raise InputError("Calib: R_rect @ Tr_velo_cam is singular")

    # ---- composite transforms -------------------------------------------------
    @property
    def velo_to_cam(self) -> np.ndarray:
        """4x4 LiDAR -> rectified camera: ``R_rect(4x4) @ Tr_velo_cam(4x4)``."""
        return _to_4x4(self.R_rect) @ _to_4x4(self.Tr_velo_cam)

    @property
    def cam_to_velo(self) -> np.ndarray:
        """4x4 rectified camera -> LiDAR (exact inverse, not a transpose)."""
        return np.linalg.inv(self.velo_to_cam)

    @property
    def lidar_to_image(self) -> np.ndarray:
        """3x4 projection of LiDAR points: ``P2 @ R_rect @ Tr_velo_cam``."""
        return self.P2 @ self.velo_to_cam

    @property
    def imu_to_velo(self) -> np.ndarray:
        """4x4 IMU -> LiDAR (``Tr_imu_velo``); raises if the calib has none."""
        if self.Tr_imu_velo is None:
            raise InputError("calib has no Tr_imu_velo (needed for oxts ego poses)")
        return _to_4x4(self.Tr_imu_velo)

    # ---- point transforms -----------------------------------------------------
    def lidar_to_cam(self, points_lidar: np.ndarray) -> np.ndarray:
        """LiDAR-frame points ``(N, 3+)`` -> rectified camera frame ``(N, 3)``."""
        return _homogeneous(points_lidar, "points_lidar") @ self.velo_to_cam[:3].T

    def cam_to_lidar(self, points_cam: np.ndarray) -> np.ndarray:
        """Rectified-camera points ``(N, 3+)`` -> LiDAR frame ``(N, 3)``."""
        return _homogeneous(points_cam, "points_cam") @ self.cam_to_velo[:3].T

    def project_to_image(self, points_lidar: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` (u, v) of LiDAR points in image_02.

        Points behind the camera (homogeneous depth <= 0) get NaN; use
        :meth:`image_depth` to mask them.
        """
        uvw = _homogeneous(points_lidar, "points_lidar") @ self.lidar_to_image.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[uvw[:, 2] <= 0] = np.nan
        return uv

    def image_depth(self, points_lidar: np.ndarray) -> np.ndarray:
        """Homogeneous depth ``(N,)`` of LiDAR points in front of camera 2 (metres)."""
        return _homogeneous(points_lidar, "points_lidar") @ self.lidar_to_image[2]

    def allclose(self, other: Calib, atol: float = 1e-9) -> bool:
        """True when every matrix present in both is equal to ``atol``."""
        for name in ("P0", "P1", "P2", "P3", "R_rect", "Tr_velo_cam", "Tr_imu_velo"):
            a, b = getattr(self, name), getattr(other, name)
            if (a is None) != (b is None):
                return False
            if a is not None and not np.allclose(a, b, rtol=0.0, atol=atol):
                return False
        return True


def default_calib() -> Calib:
    """A virtual KITTI-like rig (the 2011_09_26 intrinsics, axis-aligned extrinsics).

    fx = fy = 721.5377, cx = 609.5593, cy = 172.854; R_rect = I; the LiDAR
    sits 0.27 m behind and 0.08 m above cam0; cam2 is 0.06 m left of cam0
    (``P2[0, 3] = 44.857``), cam1/cam3 as in KITTI; the IMU is 0.81 m behind,
    0.32 m left of and 0.80 m below the LiDAR. Image 1242 x 375.
    """
    fx = fy = 721.5377
    intrinsics = np.array([[fx, 0.0, 609.5593], [0.0, fy, 172.854], [0.0, 0.0, 1.0]])

    def projection(offset_x: float) -> np.ndarray:
        p = np.zeros((3, 4))
        p[:, :3] = intrinsics
        p[0, 3] = offset_x
        return p

    tr_velo_cam = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27]])
    tr_imu_velo = np.eye(4)[:3].copy()
    tr_imu_velo[:, 3] = [-0.81, 0.32, -0.80]
    return Calib(
        P2=projection(44.857),
        R_rect=np.eye(3),
        Tr_velo_cam=tr_velo_cam,
        Tr_imu_velo=tr_imu_velo,
        P0=projection(0.0),
        P1=projection(-387.57),
        P3=projection(-339.52),
        image_size=DEFAULT_IMAGE_SIZE,
    )


def parse_calib_lines(
    lines: list[str], path: PathLike = "<calib>", image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE
) -> Calib:
    """Parse calib text lines (either spelling); see :func:`read_calib`."""
    found: dict[str, np.ndarray] = {}
    where: dict[str, int] = {}
    for number, text in data_lines(lines):
        if ":" in text:
            name, rest = text.split(":", 1)
            name = name.strip()
        else:
            parts = text.split(None, 1)
            name, rest = parts[0], parts[1] if len(parts) > 1 else ""
        key = _SPELLING_TO_KEY.get(name)
        if key is None:
            continue  # other entries (calib_time, S_02, ...) are not needed
        if key in found:
            raise KittiFormatError(f"{name} given twice (first on line {where[key]})", path, number)
        tokens = rest.split()
        count = _KEYS[key][1]
        if len(tokens) != count:
            raise KittiFormatError(
                f"{name} needs {count} values, found {len(tokens)}", path, number
            )
        values = [to_float(t, f"{name} value {i + 1}", path, number) for i, t in enumerate(tokens)]
        found[key] = np.array(values).reshape((3, 3) if count == 9 else (3, 4))
        where[key] = number
    for required in ("P2", "Tr_velo_cam"):
        if required not in found:
            spellings = " / ".join(_KEYS[required][0])
            raise KittiFormatError(f"calib has no {spellings} line", path)
    found.setdefault("R_rect", np.eye(3))
    try:
        return Calib(image_size=image_size, **found)
    except InputError as error:
        raise KittiFormatError(error.reason, path) from None


def read_calib(path: PathLike, image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE) -> Calib:
    """Read a KITTI calib file in the tracking or the object spelling.

    Lines with other keys are ignored. ``R_rect`` defaults to identity when
    absent; ``P2`` and ``Tr_velo_cam`` are required.

    Raises:
        KittiFormatError: missing file, missing P2/Tr_velo_cam, wrong value
            count, non-number or non-finite value, duplicate key (path:line).
    """
    return parse_calib_lines(read_lines(path, "calib"), path, image_size)


def format_calib(calib: Calib) -> str:
    """Calib text in the tracking spelling (``%.12e`` values, as KITTI writes)."""

    def row(name: str, matrix: np.ndarray) -> str:
        return name + " " + " ".join(f"{v:.12e}" for v in np.ravel(matrix)) + "\n"

    text = ""
    for name in ("P0", "P1", "P2", "P3"):
        matrix = getattr(calib, name)
        if matrix is not None:
            text += row(name + ":", matrix)
    text += row("R_rect", calib.R_rect)
    text += row("Tr_velo_cam", calib.Tr_velo_cam)
    if calib.Tr_imu_velo is not None:
        text += row("Tr_imu_velo", calib.Tr_imu_velo)
    return text


def write_calib(path: PathLike, calib: Calib) -> None:
    """Write ``calib`` in the tracking spelling, atomically."""
    atomic_write_text(path, format_calib(calib))
