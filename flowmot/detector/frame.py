"""What a simulated detector is given of one frame (:class:`GroundTruthFrame`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowmot.boxes import as_boxes
from flowmot.errors import InputError

DEFAULT_GROUND_Z = -1.73  # KITTI's HDL-64E mount height: the ground in its LiDAR frame [m]


@dataclass(frozen=True)
class GroundTruthFrame:
    """The true objects of one frame and, when simulated, the scan (LiDAR frame).

    Attributes:
        boxes: ``(M, 7)`` ground-truth boxes.
        categories: M KITTI type names (detectors find only their own categories).
        track_ids: ``(M,)`` ground-truth track ids (default 0..M-1): the key of per-track
            state and the id reported for true positives.
        num_points: ``(M,)`` LiDAR points on each object, or None on a label root (the
            i.i.d. detector needs them; the stateful one then never finds objects with
            fewer than 5).
        occluded, truncated: ``(M,)`` KITTI levels (default 0).
        points, instance, ground: the scan ``(N, >=3)``, each point's instance id (-1
            static) and ground flag; false positives are placed on static structure.
        ground_z: ground height [m] (false positives stand on it).
        pose_world_lidar: ``(4, 4)`` ego pose; with it ghosts stay put in the world.
    """

    boxes: np.ndarray
    categories: list[str]
    track_ids: np.ndarray | None = None
    num_points: np.ndarray | None = None
    occluded: np.ndarray | None = None
    truncated: np.ndarray | None = None
    points: np.ndarray | None = None
    instance: np.ndarray | None = None
    ground: np.ndarray | None = None
    ground_z: float = DEFAULT_GROUND_Z
    pose_world_lidar: np.ndarray | None = None

    def __post_init__(self) -> None:
        boxes = as_boxes(self.boxes, "boxes")
        object.__setattr__(self, "boxes", boxes)
        m = len(boxes)
        ids = np.arange(m) if self.track_ids is None else np.asarray(self.track_ids, np.int64)
        object.__setattr__(self, "track_ids", ids.reshape(-1))
        for name in ("occluded", "truncated"):
            value = getattr(self, name)
            object.__setattr__(self, name, np.zeros(m, np.int64) if value is None
                               else np.asarray(value, np.int64).reshape(-1))
        if self.num_points is not None:
            object.__setattr__(self, "num_points",
                               np.asarray(self.num_points, np.float64).reshape(-1))
        sizes = {"categories": len(self.categories), "track ids": len(self.track_ids),
                 "occlusion levels": len(self.occluded),
                 "truncation levels": len(self.truncated)}
        if self.num_points is not None:
            sizes["point counts"] = len(self.num_points)
        wrong = {k: v for k, v in sizes.items() if v != m}
        if wrong:
            raise InputError(f"detect: {m} boxes but " + ", ".join(f"{v} {k}"
                                                                    for k, v in wrong.items()))

    @classmethod
    def from_env(cls, labels: Mapping[str, Any], ground_z: float, *,
                 pose_world_lidar: np.ndarray | None = None, occluded: np.ndarray | None = None,
                 truncated: np.ndarray | None = None) -> GroundTruthFrame:
        """From a LiDAR env's labels (``info`` of a step, or ``env.labels()``): boxes,
        categories, point counts, track ids and the scan; the pose defaults to the
        mapping's ``ego_pose``."""
        scan = labels["lidar"]
        pose = labels.get("ego_pose") if pose_world_lidar is None else pose_world_lidar
        return cls(labels["boxes"], list(labels["categories"]), labels["track_ids"],
                   labels["num_points"], occluded, truncated, scan["points"], scan["instance"],
                   scan["ground"], ground_z, pose)
