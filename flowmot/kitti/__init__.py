"""KITTI tracking I/O and the LiDAR <-> camera conversions.

Everything KITTI-specific (camera frame, calib spellings, file formats) stays
inside this package; the rest of the code base sees LiDAR-frame ``(N, 7)``
boxes (:mod:`flowmot.boxes`). See ``docs/kitti.md`` for the formats and frames.
"""

from flowmot.kitti.atomic import atomic_open, atomic_write_bytes, atomic_write_text
from flowmot.kitti.calib import (
    DEFAULT_IMAGE_SIZE,
    Calib,
    default_calib,
    format_calib,
    read_calib,
    write_calib,
)
from flowmot.kitti.convert import (
    NEAR_DEPTH,
    camera_boxes_to_lidar,
    image_boxes,
    lidar_boxes_to_camera,
    observation_angle,
)
from flowmot.kitti.detections import (
    TYPE_IDS,
    TYPE_NAMES,
    Detections,
    detection_folder_name,
    format_detections,
    read_detections,
    write_detections,
)
from flowmot.kitti.tracking import TrackingRows, format_tracking, read_tracking, write_tracking
from flowmot.kitti.velodyne import read_velodyne, write_velodyne

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "NEAR_DEPTH",
    "TYPE_IDS",
    "TYPE_NAMES",
    "Calib",
    "Detections",
    "TrackingRows",
    "atomic_open",
    "atomic_write_bytes",
    "atomic_write_text",
    "camera_boxes_to_lidar",
    "default_calib",
    "detection_folder_name",
    "format_calib",
    "format_detections",
    "format_tracking",
    "image_boxes",
    "lidar_boxes_to_camera",
    "observation_angle",
    "read_calib",
    "read_detections",
    "read_tracking",
    "read_velodyne",
    "write_calib",
    "write_detections",
    "write_tracking",
    "write_velodyne",
]
