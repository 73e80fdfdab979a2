"""Extension points: a new sensor preset is one registration, and it works by name."""

from __future__ import annotations

import numpy as np
import pytest

import lidar_sim
from lidar_sim import LidarSimError, LidarSpec, get_lidar_spec, register_preset


def test_a_new_sensor_is_one_registration():
    spec = LidarSpec("Toy8", tuple(np.linspace(2.0, -20.0, 8)), 360, 10.0, min_range=0.5,
                     max_range=60.0, mount_height=1.73, range_noise_sigma=0.0,
                     dropout_prob=0.0)
    register_preset(spec)
    try:
        assert get_lidar_spec("toy8") is spec  # names are case-insensitive
        with pytest.raises(LidarSimError, match="already registered"):
            register_preset(spec)
        scene = lidar_sim.Scene([lidar_sim.Actor(1, "Car", [10, 0, 0.75, 4.0, 1.8, 1.5, 0.0],
                                                 "car")])
        scan = lidar_sim.cast_scan(scene, get_lidar_spec("toy8"),
                                   lidar_sim.sensor_pose(0, 0, 0, spec.mount_height), rng=0)
        assert set(np.unique(scan.ring)) <= set(range(8)) and (scan.instance == 1).any()
        from envs.lidar_env import lidar_spec_from_config

        assert lidar_spec_from_config({"lidar": "toy8"}) is spec  # the env finds it by name
    finally:
        lidar_sim.PRESETS.pop("toy8", None)
    with pytest.raises(LidarSimError, match="choose one of"):
        get_lidar_spec("toy8")
