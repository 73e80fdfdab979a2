"""lidar_sim: Embree ray-cast LiDAR with per-point instance labels and exact scene flow.

Pure geometry (numpy, scipy, embreex; trimesh reads users' mesh files). World frame
right-handed, z up; scans in the sensor frame (x forward, y left, z up). See
docs/lidar_sim.md.

Example:
    >>> import numpy as np
    >>> from lidar_sim import Actor, Scene, cast_scan, get_lidar_spec, sensor_pose
    >>> spec = get_lidar_spec("hdl64e")
    >>> scene = Scene([Actor(1, "Car", [10, 0, 0.75, 4.0, 1.8, 1.5, 0.0], "car")])
    >>> scan = cast_scan(scene, spec, sensor_pose(0, 0, 0, spec.mount_height), rng=0)
    >>> bool((scan.instance == 1).any())
    True
"""

from lidar_sim.errors import LidarSimError
from lidar_sim.flow import scene_flow
from lidar_sim.raycast import cast_scan
from lidar_sim.rolling import cast_scan_rolling
from lidar_sim.scan import Scan
from lidar_sim.scene import GROUND_CATEGORIES, REFLECTANCE, Actor, Scene, barrier_segments
from lidar_sim.shapes import SHAPES, load_shape
from lidar_sim.spec import PRESETS, LidarSpec, ReturnModel, get_lidar_spec, register_preset
from lidar_sim.terrain import Terrain
from lidar_sim.transforms import sensor_pose

__all__ = [
    "GROUND_CATEGORIES",
    "PRESETS",
    "REFLECTANCE",
    "SHAPES",
    "Actor",
    "LidarSimError",
    "LidarSpec",
    "Scan",
    "ReturnModel",
    "Scene",
    "Terrain",
    "barrier_segments",
    "cast_scan",
    "cast_scan_rolling",
    "get_lidar_spec",
    "load_shape",
    "scene_flow",
    "register_preset",
    "sensor_pose",
]
