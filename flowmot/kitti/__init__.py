"""KITTI tracking I/O and the LiDAR <-> camera conversions.

Everything KITTI-specific (camera frame, calib spellings, file formats) stays
inside this package; the rest of the code base sees LiDAR-frame ``(N, 7)``
boxes (:mod:`flowmot.boxes`). See ``docs/kitti.md`` for the formats and frames.
"""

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
from flowmot.kitti.ego import EgoEstimate, ego_from_boxes, ego_from_labels
from flowmot.kitti.layout import (
    calib_path,
    detection_path,
    label_path,
    oxts_path,
    results_path,
    scene_flow_path,
    split_path,
    velodyne_dir,
    velodyne_path,
)
from flowmot.kitti.oxts import (
    OXTS_FIELDS,
    format_oxts,
    lidar_poses_to_imu_poses,
    oxts_to_lidar_poses,
    oxts_to_poses,
    poses_to_oxts,
    read_oxts,
    relative_pose,
    write_oxts,
)
from flowmot.kitti.seqmap import SeqmapEntry, read_seqmap, write_seqmap
from flowmot.kitti.sequence import KittiFrame, KittiSequence
from flowmot.kitti.splits import (
    KITTI_TRAIN_SEQUENCES,
    KITTI_VAL_SEQUENCES,
    downsample_frames,
    keep_every_for_hz,
    normalise_sequence,
    present_sequences,
    read_split_file,
    split_sequences,
    write_split_file,
)
from flowmot.kitti.tracking import (
    LABEL_TYPES,
    TrackingRows,
    check_label_types,
    format_tracking,
    read_tracking,
    write_tracking,
)
from flowmot.kitti.velodyne import read_velodyne, write_velodyne

__all__ = [
    "LABEL_TYPES",
    "check_label_types",
    "DEFAULT_IMAGE_SIZE",
    "KITTI_TRAIN_SEQUENCES",
    "KITTI_VAL_SEQUENCES",
    "NEAR_DEPTH",
    "OXTS_FIELDS",
    "TYPE_IDS",
    "TYPE_NAMES",
    "Calib",
    "Detections",
    "EgoEstimate",
    "KittiFrame",
    "KittiSequence",
    "SeqmapEntry",
    "TrackingRows",
    "camera_boxes_to_lidar",
    "default_calib",
    "detection_folder_name",
    "downsample_frames",
    "ego_from_boxes",
    "ego_from_labels",
    "format_calib",
    "format_detections",
    "format_oxts",
    "format_tracking",
    "image_boxes",
    "keep_every_for_hz",
    "lidar_boxes_to_camera",
    "lidar_poses_to_imu_poses",
    "normalise_sequence",
    "observation_angle",
    "oxts_to_lidar_poses",
    "oxts_to_poses",
    "poses_to_oxts",
    "present_sequences",
    "read_calib",
    "read_detections",
    "read_oxts",
    "read_seqmap",
    "read_split_file",
    "read_tracking",
    "read_velodyne",
    "relative_pose",
    "split_sequences",
    "write_calib",
    "write_detections",
    "write_oxts",
    "write_seqmap",
    "write_split_file",
    "write_tracking",
    "write_velodyne",
    "calib_path",
    "detection_path",
    "label_path",
    "oxts_path",
    "results_path",
    "scene_flow_path",
    "split_path",
    "velodyne_dir",
    "velodyne_path",
]
