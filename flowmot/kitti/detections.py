"""AB3DMOT detection files: ``<root>/detection/<detector>_<Category>_<split>/SSSS.txt``.

One comma-separated line per detection, 15 columns::

    frame,type_id,x1,y1,x2,y2,score,h,w,l,x,y,z,rotation_y,alpha

``type_id`` 1 = Pedestrian, 2 = Car, 3 = Cyclist; the 3D box is a KITTI
camera box (bottom-face centre in the rectified camera frame). Frames without
detections simply have no lines, and an empty file means no detections at all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import PathLike, check_columns, data_lines, read_lines, to_float, to_int
from flowmot.kitti.calib import Calib
from flowmot.kitti.convert import camera_boxes_to_lidar, image_boxes, lidar_boxes_to_camera

DETECTION_COLUMNS = 15
COLUMN_NAMES = (
    "frame",
    "type_id",
    "x1",
    "y1",
    "x2",
    "y2",
    "score",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "rotation_y",
    "alpha",
)
TYPE_NAMES = {1: "Pedestrian", 2: "Car", 3: "Cyclist"}
TYPE_IDS = {name: type_id for type_id, name in TYPE_NAMES.items()}


def detection_folder_name(detector: str, category: str, split: str) -> str:
    """AB3DMOT's folder name, e.g. ``pointrcnn_Car_val``."""
    return f"{detector}_{category}_{split}"


@dataclass(eq=False)
class Detections:
    """Columnar AB3DMOT detections of one sequence (camera-frame boxes).

    Attributes:
        frame: ``(N,)`` int64; type_id: ``(N,)`` int64 (1 Ped, 2 Car, 3 Cyc);
        bbox: ``(N, 4)`` x1, y1, x2, y2 pixels; score: ``(N,)`` (any real, as
        PointRCNN's logits); dims_hwl: ``(N, 3)``; location: ``(N, 3)`` bottom
        centre, rectified camera frame; rotation_y, alpha: ``(N,)`` radians.
    """

    frame: np.ndarray
    type_id: np.ndarray
    bbox: np.ndarray
    score: np.ndarray
    dims_hwl: np.ndarray
    location: np.ndarray
    rotation_y: np.ndarray
    alpha: np.ndarray

    def __post_init__(self) -> None:
        self.frame = np.asarray(self.frame, dtype=np.int64).reshape(-1)
        self.type_id = np.asarray(self.type_id, dtype=np.int64).reshape(-1)
        self.bbox = np.asarray(self.bbox, dtype=np.float64).reshape(-1, 4)
        self.dims_hwl = np.asarray(self.dims_hwl, dtype=np.float64).reshape(-1, 3)
        self.location = np.asarray(self.location, dtype=np.float64).reshape(-1, 3)
        for name in ("score", "rotation_y", "alpha"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(-1))
        n = len(self.frame)
        for name in ("type_id", "bbox", "score", "dims_hwl", "location", "rotation_y", "alpha"):
            if len(getattr(self, name)) != n:
                raise InputError(f"Detections.{name} has {len(getattr(self, name))} rows, not {n}")
        unknown = set(self.type_id.tolist()) - set(TYPE_NAMES)
        if unknown:
            raise InputError(f"Detections.type_id must be 1, 2 or 3, got {sorted(unknown)}")

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def type(self) -> list[str]:
        """Category names of the rows."""
        return [TYPE_NAMES[int(t)] for t in self.type_id]

    @classmethod
    def empty(cls) -> Detections:
        z = np.zeros(0)
        return cls(z, z, np.zeros((0, 4)), z, np.zeros((0, 3)), np.zeros((0, 3)), z, z)

    @classmethod
    def from_lidar_boxes(
        cls,
        frame: np.ndarray | int,
        types: Sequence[str] | str,
        boxes_lidar: np.ndarray,
        score: np.ndarray,
        calib: Calib,
    ) -> Detections:
        """Detections from LiDAR-frame boxes (camera fields and 2D boxes computed)."""
        dims, location, rotation_y, alpha = lidar_boxes_to_camera(boxes_lidar, calib)
        n = len(dims)
        names = [types] * n if isinstance(types, str) else list(types)
        try:
            type_id = [TYPE_IDS[name] for name in names]
        except KeyError as error:
            raise InputError(f"AB3DMOT detections have no type {error.args[0]!r}") from None
        bbox, _ = image_boxes(boxes_lidar, calib)
        return cls(
            np.broadcast_to(np.asarray(frame), (n,)),
            type_id,
            bbox,
            score,
            dims,
            location,
            rotation_y,
            alpha,
        )

    @classmethod
    def concat(cls, parts: Sequence[Detections]) -> Detections:
        """Stack detections."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        names = ("frame", "type_id", "bbox", "score", "dims_hwl", "location", "rotation_y", "alpha")
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in names))

    def select(self, mask: np.ndarray) -> Detections:
        """Rows picked by a boolean mask or an index array."""
        index = np.asarray(mask)
        index = np.flatnonzero(index) if index.dtype == bool else index.astype(np.int64)
        return Detections(
            self.frame[index],
            self.type_id[index],
            self.bbox[index],
            self.score[index],
            self.dims_hwl[index],
            self.location[index],
            self.rotation_y[index],
            self.alpha[index],
        )

    def at_frame(self, frame: int) -> Detections:
        """Detections of one frame (empty if the file skips it)."""
        return self.select(self.frame == frame)

    def of_type(self, category: str) -> Detections:
        """Detections of one category (``"Car"``, ``"Pedestrian"``, ``"Cyclist"``)."""
        if category not in TYPE_IDS:
            raise InputError(
                f"unknown detection category {category!r}; use one of {sorted(TYPE_IDS)}"
            )
        return self.select(self.type_id == TYPE_IDS[category])

    def boxes_lidar(self, calib: Calib) -> np.ndarray:
        """``(N, 7)`` LiDAR-frame boxes."""
        return camera_boxes_to_lidar(self.dims_hwl, self.location, self.rotation_y, calib)


def read_detections(path: PathLike) -> Detections:
    """Read an AB3DMOT detection file (an empty file is zero detections).

    Raises:
        KittiFormatError: missing file, not 15 columns, a non-number, NaN/inf,
            a negative or non-integer frame, or a type_id other than 1/2/3 (path:line).
    """
    frames: list[int] = []
    type_ids: list[int] = []
    values: list[list[float]] = []
    for number, text in data_lines(read_lines(path, "detection")):
        tokens = [t.strip() for t in text.split(",")]
        check_columns(tokens, (DETECTION_COLUMNS,), path, number)
        frames.append(to_int(tokens[0], "frame", path, number))
        if frames[-1] < 0:
            raise KittiFormatError(f"frame must be >= 0, got {tokens[0]}", path, number)
        type_id = to_int(tokens[1], "type_id", path, number)
        if type_id not in TYPE_NAMES:
            raise KittiFormatError(
                f"type_id must be 1 (Pedestrian), 2 (Car) or 3 (Cyclist), got {type_id}",
                path,
                number,
            )
        type_ids.append(type_id)
        values.append([to_float(tokens[i], COLUMN_NAMES[i], path, number) for i in range(2, 15)])
    if not frames:
        return Detections.empty()
    v = np.array(values)
    return Detections(
        frames, type_ids, v[:, 0:4], v[:, 4], v[:, 5:8], v[:, 8:11], v[:, 11], v[:, 12]
    )


def format_detections(dets: Detections, decimals: int = 6) -> str:
    """Detections as AB3DMOT text (``decimals`` fixed decimals for floats)."""
    values = np.concatenate(
        [
            dets.bbox,
            dets.score[:, None],
            dets.dims_hwl,
            dets.location,
            dets.rotation_y[:, None],
            dets.alpha[:, None],
        ],
        axis=1,
    )
    if not np.isfinite(values).all():
        raise InputError("detections contain NaN or inf")
    values = np.round(values, decimals) + 0.0
    fmt = "%d,%d," + ",".join([f"%.{decimals}f"] * 13) + "\n"
    return "".join(fmt % (dets.frame[k], dets.type_id[k], *values[k]) for k in range(len(dets)))


def write_detections(path: PathLike, dets: Detections, decimals: int = 6) -> None:
    """Write an AB3DMOT detection file, atomically (parents created)."""
    atomic_write_text(path, format_detections(dets, decimals))
