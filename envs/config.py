"""Configuration helpers of the LiDAR traffic environments (the bottom of ``envs``).

A configuration is a plain mapping (HighwayEnv style). The base configuration,
every key with its unit, is :meth:`envs.lidar_env.LidarTrafficEnv.default_config`;
each scenario class (:mod:`envs.scenarios`) overrides some keys, then the user's
mapping overrides those. Keys:

- ``traffic`` is passed to the highway-env environment underneath (its own
  keys: ``vehicles_count``, ``vehicles_density``, ``lanes_count``, ...).
- everything else is ours: sensor, frame rate, speeds, roadside content.

This module imports nothing else of ``envs`` but :mod:`envs.observation`.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from envs.observation import OBSERVATION_MODES
from flowmot.errors import InputError

# KITTI-like object sizes [m] (means of KITTI's training labels, rounded), with
# the relative spread used when drawing a size for a new object.
VEHICLE_TYPES: dict[str, dict[str, Any]] = {
    # category: probability of a moving vehicle being this type, l w h [m], shape for lidar_sim
    "Car": {"p": 0.80, "lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"},
    "Van": {"p": 0.13, "lwh": (5.1, 1.95, 2.2), "spread": 0.06, "shape": "van"},
    "Truck": {"p": 0.07, "lwh": (8.5, 2.5, 3.2), "spread": 0.10, "shape": "truck"},
}
VRU_TYPES: dict[str, dict[str, Any]] = {
    "Pedestrian": {"lwh": (0.8, 0.65, 1.75), "spread": 0.08, "shape": "pedestrian",
                   "speed": (0.8, 1.8)},  # walking speed range [m/s]
    "Cyclist": {"lwh": (1.75, 0.6, 1.75), "spread": 0.06, "shape": "cyclist",
                "speed": (3.0, 6.5)},  # riding speed range [m/s]
}


def merge_config(base: dict[str, Any], *layers: dict[str, Any] | None) -> dict[str, Any]:
    """``base`` updated by each layer in turn: ``traffic`` is merged one level deep,
    other keys are replaced (deep copies). Values are not checked.

    Raises:
        InputError: a key that is not in ``base``.
    """
    config = copy.deepcopy(base)
    for layer in layers:
        for key, value in (layer or {}).items():
            if key not in base:
                raise InputError(
                    f"unknown config key {key!r}; valid: {', '.join(sorted(base))}"
                )
            if key == "traffic":
                config["traffic"] = {**config["traffic"], **copy.deepcopy(value)}
            else:
                config[key] = copy.deepcopy(value)
    return config


def simulation_frequency(frame_rate: float, min_frequency: float) -> tuple[float, int]:
    """Simulation frequency [Hz] and sub-steps per scan for a frame rate.

    The simulation frequency is the smallest integer multiple of the frame
    rate that is at least ``min_frequency`` (10 Hz -> 10 Hz, 1 sub-step;
    2.5 Hz -> 10 Hz, 4; 3 Hz -> 12 Hz, 4; 20 Hz -> 20 Hz, 1).

    Raises:
        InputError: a frame rate that is not positive, or one whose ratio
            highway-env's floor division would truncate.
    """
    if not (isinstance(frame_rate, int | float) and math.isfinite(frame_rate) and frame_rate > 0):
        raise InputError(f"frame rate must be a positive number of Hz, got {frame_rate!r}")
    substeps = max(1, math.ceil(min_frequency / frame_rate - 1e-9))
    sim = frame_rate * substeps
    if int(sim // frame_rate) != substeps:
        raise InputError(
            f"frame rate {frame_rate} Hz: simulation frequency {sim} Hz is not an exact "
            f"multiple in floating point; use a rate like 10, 5, 2.5, 2 or 1 Hz"
        )
    return float(sim), substeps


def validate_config(config: dict[str, Any]) -> None:
    """Check the values of a full configuration.

    Raises:
        InputError: naming the key and the allowed values.
    """
    simulation_frequency(config["frame_rate"], config["min_simulation_frequency"])
    if config["ego_controller"] not in ("idm", "action", "constant"):
        raise InputError(
            f"ego_controller {config['ego_controller']!r}; valid: idm, action, constant"
        )
    for key in ("speed_scale", "duration", "max_range"):
        if not float(config[key]) > 0:
            raise InputError(f"{key} must be > 0, got {config[key]!r}")
    if not 0.0 <= float(config["building_density"]) <= 1.0:
        raise InputError(f"building_density must be in [0, 1], got {config['building_density']!r}")
    for key in ("terrain_roughness", "terrain_undulation", "terrain_verge"):
        if not 0.0 <= float(config[key]) <= 0.3:
            raise InputError(f"{key} must be in [0, 0.3] m, got {config[key]!r}")
    if not 0.0 <= float(config["terrain_camber"]) <= 0.05:
        raise InputError(f"terrain_camber must be in [0, 0.05] m/m, got "
                         f"{config['terrain_camber']!r}")
    if not 0.0 <= float(config["parked_density"]) <= 1.0:
        raise InputError(f"parked_density must be in [0, 1], got {config['parked_density']!r}")
    for key in ("pedestrians", "crossing_pedestrians", "cyclists"):
        if int(config[key]) < 0:
            raise InputError(f"{key} must be >= 0, got {config[key]!r}")
    if config["ego_speed"] is not None and not float(config["ego_speed"]) >= 0:
        raise InputError(f"ego_speed must be >= 0 m/s, got {config['ego_speed']!r}")
    if config["observation"] not in OBSERVATION_MODES:
        raise InputError(f"observation {config['observation']!r}; valid: "
                         f"{', '.join(OBSERVATION_MODES)} (tracks: flowmot.rl)")
    for key in ("objects_count", "bev_cells"):
        value = config[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError(f"{key} must be an integer >= 1, got {value!r}")
    for key in ("objects_range", "bev_range"):
        if not float(config[key]) > 0:
            raise InputError(f"{key} must be > 0 m, got {config[key]!r}")
    if config["cast_scan"] not in (None, True, False):
        raise InputError(f"cast_scan must be None, True or False, got {config['cast_scan']!r}")
    total = sum(float(t["p"]) for t in config["vehicle_types"].values())
    if not total > 0:
        raise InputError("vehicle_types: probabilities must add up to more than 0")
