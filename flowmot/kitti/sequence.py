"""Frame-by-frame reader of one sequence of a KITTI-layout root.

Layout (see docs/architecture.md)::

    <root>/training/velodyne/SSSS/FFFFFF.bin
    <root>/training/calib/SSSS.txt
    <root>/training/label_02/SSSS.txt      (optional: no labels on the test split)
    <root>/training/oxts/SSSS.txt          (optional: ego poses)
    <root>/detection/<detector>_<Category>_<split>/SSSS.txt   (AB3DMOT detections)

The sequence's frames are ``0 .. n-1`` with ``n`` the largest of: the highest
``.bin`` number + 1, the highest labelled frame + 1 and the oxts line count.
A frame inside that range whose ``.bin`` is missing raises a
:class:`~flowmot.errors.KittiFormatError` naming the file when it is read.
Detection files may skip frames: those frames get empty detections.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowmot.errors import KittiFormatError
from flowmot.kitti import layout
from flowmot.kitti._text import PathLike, data_line_numbers
from flowmot.kitti.calib import DEFAULT_IMAGE_SIZE, Calib, read_calib
from flowmot.kitti.detections import Detections, read_detections
from flowmot.kitti.oxts import oxts_to_lidar_poses, read_oxts
from flowmot.kitti.splits import normalise_sequence
from flowmot.kitti.tracking import TrackingRows, check_label_types, read_tracking
from flowmot.kitti.velodyne import read_velodyne


@dataclass(eq=False)
class KittiFrame:
    """One frame of a sequence.

    Attributes:
        index: the KITTI frame number (not the position after down-sampling).
        points: ``(N, 4)`` float32 LiDAR-frame x, y, z, reflectance, or None
            when the reader was built with ``load_points=False``.
        labels: this frame's label rows, or None when the sequence has no labels.
        detections: this frame's detections (possibly empty), or None when no
            detection set was named.
        calib: the sequence's calib.
        pose_world_lidar: 4x4 world-from-LiDAR pose from oxts, or None.
    """

    index: int
    points: np.ndarray | None
    labels: TrackingRows | None
    detections: Detections | None
    calib: Calib
    pose_world_lidar: np.ndarray | None = None


class KittiSequence:
    """Reader of one sequence: ``len(seq)`` frames, ``seq[i]`` a :class:`KittiFrame`.

    Args:
        root: the folder holding ``training/`` and ``detection/``.
        seq: sequence id (``"0001"`` or ``1``).
        detections: name of a detection folder under ``<root>/detection``
            (``<detector>_<Category>_<split>``, e.g. ``pointrcnn_Car_val``), or None.
        frame_ids: the frames to visit (e.g. from
            :func:`~flowmot.kitti.splits.downsample_frames`); default all.
        load_points: read the ``.bin`` files (False for label-only work).
        subset: ``training`` or ``testing``.
        image_size: image size stored on the calib.

    Raises:
        KittiFormatError: a missing calib or detection file, a missing
            velodyne folder (when ``load_points``), an oxts file shorter than
            the sequence, or any malformed file.
    """

    def __init__(
        self,
        root: PathLike,
        seq: str | int,
        detections: str | None = None,
        frame_ids: Iterable[int] | None = None,
        load_points: bool = True,
        subset: str = "training",
        image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    ) -> None:
        self.root = Path(root)
        self.sequence = normalise_sequence(seq)
        self.subset = subset
        self.velodyne_dir = layout.velodyne_dir(root, self.sequence, subset)
        self.load_points = load_points
        self.calib = read_calib(
            layout.calib_path(root, self.sequence, subset), image_size=image_size
        )
        label_path = layout.label_path(root, self.sequence, subset)
        self.labels: TrackingRows | None = (
            read_tracking(label_path) if label_path.is_file() else None
        )
        if self.labels is not None:
            check_label_types(self.labels, label_path)
        oxts_path = layout.oxts_path(root, self.sequence, subset)
        self.oxts: np.ndarray | None = read_oxts(oxts_path) if oxts_path.is_file() else None
        self.detections: Detections | None = None
        self.detections_name = detections
        if detections is not None:
            self.detections = read_detections(
                layout.detection_path(root, detections, self.sequence)
            )
        bin_ids = self._bin_ids()
        if load_points and bin_ids is None:
            raise KittiFormatError("velodyne folder not found", self.velodyne_dir)
        candidates = [0]
        if bin_ids:
            candidates.append(max(bin_ids) + 1)
        if self.labels is not None and len(self.labels):
            candidates.append(int(self.labels.frame.max()) + 1)
        self.n_frames = max(candidates)
        self.poses_world_lidar: np.ndarray | None = None
        if self.oxts is not None:
            # frames the scans and poses both lack: the label file is at fault
            self._check_labels_within(label_path, max(len(self.oxts), max(bin_ids or [-1]) + 1),
                                      oxts_path)
            if len(self.oxts) < self.n_frames:
                raise KittiFormatError(
                    f"oxts has {len(self.oxts)} lines but the sequence has {self.n_frames} frames",
                    oxts_path,
                )
            self.n_frames = len(self.oxts)
            if self.calib.Tr_imu_velo is not None:
                self.poses_world_lidar = oxts_to_lidar_poses(self.oxts, self.calib)
        if self.detections is not None:
            self._check_detections_within(
                layout.detection_path(root, detections, self.sequence))
        all_ids = np.arange(self.n_frames, dtype=np.int64)
        self.frame_ids = all_ids if frame_ids is None else np.asarray(list(frame_ids), np.int64)
        outside = self.frame_ids[(self.frame_ids < 0) | (self.frame_ids >= self.n_frames)]
        if len(outside):
            raise KittiFormatError(
                f"frame {int(outside[0])} is outside the sequence (0..{self.n_frames - 1})",
                self.velodyne_dir,
            )

    def _check_labels_within(self, label_path: Path, n_frames: int, oxts_path: Path) -> None:
        """A label frame past both the oxts' last line and the last scan is the label file's
        fault (named with its line), not the oxts file's."""
        if self.labels is None or not len(self.labels):
            return
        beyond = np.flatnonzero(self.labels.frame >= n_frames)
        if len(beyond):
            line = data_line_numbers(label_path, "label")[int(beyond[0])]
            raise KittiFormatError(
                f"frame {int(self.labels.frame[beyond[0]])} is beyond the sequence's "
                f"{n_frames} frames (0..{n_frames - 1}: {oxts_path.name} poses and velodyne "
                f"scans); {len(beyond)} label rows are outside", label_path, line)

    def _check_detections_within(self, path: Path) -> None:
        """Detections for frames the sequence does not have are an error (never ignored)."""
        assert self.detections is not None
        beyond = np.flatnonzero(self.detections.frame >= self.n_frames)
        if len(beyond):
            line = data_line_numbers(path, "detection")[int(beyond[0])]
            raise KittiFormatError(
                f"frame {int(self.detections.frame[beyond[0]])} is outside sequence "
                f"{self.sequence} (frames 0..{self.n_frames - 1}); {len(beyond)} detection rows "
                "are outside", path, line)

    def _bin_ids(self) -> list[int] | None:
        if not self.velodyne_dir.is_dir():
            return None
        return [int(p.stem) for p in self.velodyne_dir.glob("*.bin") if p.stem.isdigit()]

    def velodyne_path(self, frame: int) -> Path:
        """Path of a frame's ``.bin``."""
        return layout.velodyne_path(self.root, self.sequence, frame, self.subset)

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, i: int) -> KittiFrame:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame position {i} out of range for {len(self)} frames")
        frame = int(self.frame_ids[i])
        points = None
        if self.load_points:
            path = self.velodyne_path(frame)
            if not path.is_file():
                raise KittiFormatError(
                    f"missing velodyne file for frame {frame} of sequence {self.sequence}", path
                )
            points = read_velodyne(path)
        return KittiFrame(
            index=frame,
            points=points,
            labels=None if self.labels is None else self.labels.at_frame(frame),
            detections=None if self.detections is None else self.detections.at_frame(frame),
            calib=self.calib,
            pose_world_lidar=None
            if self.poses_world_lidar is None
            else self.poses_world_lidar[frame],
        )

    def __iter__(self) -> Iterator[KittiFrame]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        return (
            f"KittiSequence(root={str(self.root)!r}, seq={self.sequence!r}, "
            f"detections={self.detections_name!r}, frames={len(self)})"
        )
