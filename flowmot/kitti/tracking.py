"""KITTI tracking labels (``label_02``, 17 columns) and tracking results (18, + score).

One space-separated line per object per frame::

    frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]

(x, y, z) is the bottom-face centre in the rectified camera frame. DontCare
rows carry placeholders: track_id -1, dims -1, location -1000, rotation_y -10.
Integers (frame, track_id, truncated, occluded) are written as integers and
all floats with ``decimals`` (default 6) fixed decimals, as KITTI does, so a
file read back and written again is byte-identical.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import (
    PathLike,
    check_columns,
    data_line_numbers,
    data_lines,
    read_lines,
    to_float,
    to_int,
)
from flowmot.kitti.calib import Calib
from flowmot.kitti.convert import camera_boxes_to_lidar, image_boxes, lidar_boxes_to_camera

LABEL_COLUMNS = 17
RESULT_COLUMNS = 18
COLUMN_NAMES = (
    "frame",
    "track_id",
    "type",
    "truncated",
    "occluded",
    "alpha",
    "x1",
    "y1",
    "x2",
    "y2",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "rotation_y",
    "score",
)
DONTCARE = "DontCare"
#: Object types of KITTI tracking labels (devkit, plus ``Person``, which the tracking
#: labels use). An unknown type in ``label_02`` is refused, not dropped: see
#: :func:`check_label_types`.
LABEL_TYPES = frozenset({"Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Person",
                         "Cyclist", "Tram", "Misc", DONTCARE})


@dataclass(eq=False)
class TrackingRows:
    """Columnar KITTI tracking rows (labels or results), camera frame.

    Attributes:
        frame: ``(N,)`` int64 frame numbers.
        track_id: ``(N,)`` int64 (-1 for DontCare).
        type: N category names (``Car``, ``Pedestrian``, ``DontCare``, ...).
        truncated, occluded: ``(N,)`` int64 (KITTI: 0-2 and 0-3; -1 for DontCare).
        alpha: ``(N,)`` observation angle (radians).
        bbox: ``(N, 4)`` 2D box x1, y1, x2, y2 in image_02 pixels.
        dims_hwl: ``(N, 3)`` height, width, length (metres).
        location: ``(N, 3)`` bottom-face centre, rectified camera frame.
        rotation_y: ``(N,)`` rotation about camera y (radians).
        score: ``(N,)`` confidence for results, None for labels.
    """

    frame: np.ndarray
    track_id: np.ndarray
    type: list[str]
    truncated: np.ndarray
    occluded: np.ndarray
    alpha: np.ndarray
    bbox: np.ndarray
    dims_hwl: np.ndarray
    location: np.ndarray
    rotation_y: np.ndarray
    score: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.type)
        self.type = [str(t) for t in self.type]
        for name in ("frame", "track_id", "truncated", "occluded"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.int64).reshape(-1))
        for name, width in (
            ("alpha", 0),
            ("bbox", 4),
            ("dims_hwl", 3),
            ("location", 3),
            ("rotation_y", 0),
            ("score", 0),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            shape = (-1,) if width == 0 else (-1, width)
            setattr(self, name, np.asarray(value, dtype=np.float64).reshape(shape))
        for name in (
            COLUMN_NAMES[:2]
            + COLUMN_NAMES[3:6]
            + ("bbox", "dims_hwl", "location", "rotation_y", "score")
        ):
            value = getattr(self, name, None)
            if value is not None and len(value) != n:
                raise InputError(f"TrackingRows.{name} has {len(value)} rows, type has {n}")

    def __len__(self) -> int:
        return len(self.type)

    @classmethod
    def empty(cls, with_score: bool = False) -> TrackingRows:
        """Zero rows (with an empty score column when ``with_score``)."""
        z = np.zeros(0)
        return cls(
            z,
            z,
            [],
            z,
            z,
            z,
            np.zeros((0, 4)),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            z,
            z.copy() if with_score else None,
        )

    @classmethod
    def from_lidar_boxes(
        cls,
        frame: np.ndarray | int,
        track_id: np.ndarray,
        types: Sequence[str],
        boxes_lidar: np.ndarray,
        calib: Calib,
        score: np.ndarray | None = None,
        truncated: np.ndarray | int = 0,
        occluded: np.ndarray | int = 0,
    ) -> TrackingRows:
        """Rows from LiDAR-frame boxes: camera fields, alpha and 2D boxes computed.

        The 2D box is the clipped projection (:func:`image_boxes`); boxes not
        visible in the image get ``[0, 0, 0, 0]``.
        """
        dims, location, rotation_y, alpha = lidar_boxes_to_camera(boxes_lidar, calib)
        n = len(dims)
        bbox, _ = image_boxes(boxes_lidar, calib)
        return cls(
            frame=np.broadcast_to(np.asarray(frame), (n,)),
            track_id=np.asarray(track_id).reshape(-1),
            type=list(types),
            truncated=np.broadcast_to(np.asarray(truncated), (n,)),
            occluded=np.broadcast_to(np.asarray(occluded), (n,)),
            alpha=alpha,
            bbox=bbox,
            dims_hwl=dims,
            location=location,
            rotation_y=rotation_y,
            score=score,
        )

    @classmethod
    def concat(cls, parts: Sequence[TrackingRows]) -> TrackingRows:
        """Stack rows; the score column is kept only if every part has one."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        with_score = all(p.score is not None for p in parts)
        return cls(
            *(
                np.concatenate([getattr(p, name) for p in parts])
                if name != "type"
                else [t for p in parts for t in p.type]
                for name in (
                    "frame",
                    "track_id",
                    "type",
                    "truncated",
                    "occluded",
                    "alpha",
                    "bbox",
                    "dims_hwl",
                    "location",
                    "rotation_y",
                )
            ),
            score=np.concatenate([p.score for p in parts]) if with_score else None,
        )

    def select(self, mask: np.ndarray) -> TrackingRows:
        """Rows picked by a boolean mask or an index array."""
        index = np.asarray(mask)
        index = np.flatnonzero(index) if index.dtype == bool else index.astype(np.int64)
        return TrackingRows(
            self.frame[index],
            self.track_id[index],
            [self.type[i] for i in index],
            self.truncated[index],
            self.occluded[index],
            self.alpha[index],
            self.bbox[index],
            self.dims_hwl[index],
            self.location[index],
            self.rotation_y[index],
            None if self.score is None else self.score[index],
        )

    def at_frame(self, frame: int) -> TrackingRows:
        """Rows of one frame."""
        return self.select(self.frame == frame)

    def dontcare_mask(self) -> np.ndarray:
        """``(N,)`` bool: True for DontCare rows."""
        return np.array([t == DONTCARE for t in self.type], dtype=bool)

    def without_dontcare(self) -> TrackingRows:
        """The rows that are real objects."""
        return self.select(~self.dontcare_mask())

    def of_types(self, types: str | Sequence[str]) -> TrackingRows:
        """Rows whose type is in ``types``."""
        wanted = {types} if isinstance(types, str) else set(types)
        return self.select(np.array([t in wanted for t in self.type], dtype=bool))

    def boxes_lidar(self, calib: Calib) -> np.ndarray:
        """``(N, 7)`` LiDAR-frame boxes of all rows (DontCare rows give meaningless
        boxes with negative sizes: drop them first with :meth:`without_dontcare`)."""
        return camera_boxes_to_lidar(self.dims_hwl, self.location, self.rotation_y, calib)


def _parse(lines: list[str], path: PathLike) -> TrackingRows:
    ints: list[list[int]] = []
    floats: list[list[float]] = []
    types: list[str] = []
    columns = None
    for number, text in data_lines(lines):
        tokens = text.split()
        check_columns(tokens, (LABEL_COLUMNS, RESULT_COLUMNS), path, number)
        if columns is None:
            columns = len(tokens)
        elif len(tokens) != columns:
            raise KittiFormatError(
                f"found {len(tokens)} columns but earlier lines have {columns}", path, number
            )
        ints.append([to_int(tokens[i], COLUMN_NAMES[i], path, number) for i in (0, 1, 3, 4)])
        if ints[-1][0] < 0:
            raise KittiFormatError(f"frame must be >= 0, got {tokens[0]}", path, number)
        if ints[-1][1] < -1:
            raise KittiFormatError(f"track_id must be >= 0 (or -1, DontCare), got {tokens[1]}",
                                   path, number)
        floats.append(
            [to_float(tokens[i], COLUMN_NAMES[i], path, number) for i in range(5, len(tokens))]
        )
        types.append(tokens[2])
    if columns is None:
        return TrackingRows.empty()
    i = np.array(ints, dtype=np.int64)
    f = np.array(floats, dtype=np.float64)
    return TrackingRows(
        frame=i[:, 0],
        track_id=i[:, 1],
        type=types,
        truncated=i[:, 2],
        occluded=i[:, 3],
        alpha=f[:, 0],
        bbox=f[:, 1:5],
        dims_hwl=f[:, 5:8],
        location=f[:, 8:11],
        rotation_y=f[:, 11],
        score=f[:, 12] if columns == RESULT_COLUMNS else None,
    )


def read_tracking(path: PathLike) -> TrackingRows:
    """Read a ``label_02`` file (17 columns) or a results file (18, score).

    An empty file gives zero rows (score None). Blank lines are skipped.

    Raises:
        KittiFormatError: missing file, wrong or mixed column counts, a
            non-number, NaN/inf, or a non-integer frame/id/truncated/occluded
            (message ``path:line: reason``).
    """
    return _parse(read_lines(path, "tracking"), path)


def check_label_types(rows: TrackingRows, path: PathLike) -> None:
    """Refuse a ``label_02`` file holding an object type KITTI does not define.

    Rejected rather than warned about: the evaluator picks ground truth by type,
    so a misspelt type (``car``, ``Cars``) would silently remove objects from the
    ground truth and raise sAMOTA. The message names the first row's file:line
    and counts the rows.

    Raises:
        KittiFormatError: ``path:line: unknown object type ...``.
    """
    unknown = [k for k, name in enumerate(rows.type) if name not in LABEL_TYPES]
    if unknown:
        lines = data_line_numbers(path, "label")
        names = sorted({rows.type[k] for k in unknown})
        raise KittiFormatError(
            f"unknown object type {rows.type[unknown[0]]!r} ({len(unknown)} rows with "
            f"{', '.join(map(repr, names))}); KITTI types: {', '.join(sorted(LABEL_TYPES))}",
            path, lines[unknown[0]])


def format_tracking(rows: TrackingRows, decimals: int = 6) -> str:
    """Rows as KITTI tracking text (18 columns when ``rows.score`` is set)."""
    bad = [t for t in rows.type if not t or any(c.isspace() for c in t)]
    if bad:
        raise InputError(f"type names must be non-empty without spaces: {bad[0]!r}")
    floats = [
        rows.alpha[:, None],
        rows.bbox,
        rows.dims_hwl,
        rows.location,
        rows.rotation_y[:, None],
    ]
    if rows.score is not None:
        floats.append(rows.score[:, None])
    values = np.concatenate(floats, axis=1) if len(rows) else np.zeros((0, 13))
    if not np.isfinite(values).all():
        raise InputError("tracking rows contain NaN or inf")
    values = np.round(values, decimals) + 0.0  # no "-0.000000"
    fmt = "%d %d %s %d %d " + " ".join([f"%.{decimals}f"] * values.shape[1]) + "\n"
    return "".join(
        fmt
        % (
            rows.frame[k],
            rows.track_id[k],
            rows.type[k],
            rows.truncated[k],
            rows.occluded[k],
            *values[k],
        )
        for k in range(len(rows))
    )


def write_tracking(path: PathLike, rows: TrackingRows, decimals: int = 6) -> None:
    """Write rows as a label/results file, atomically (parents created)."""
    atomic_write_text(path, format_tracking(rows, decimals))
