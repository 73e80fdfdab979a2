"""Default configuration of the LiDAR traffic environments.

A configuration is a plain mapping (HighwayEnv style) with units in comments.
Every environment starts from :data:`DEFAULT_CONFIG`, applies its scenario
class's ``default_config()`` (``envs.scenarios``, HighwayEnv style), then the
user's mapping. Keys:

- ``traffic`` is passed to the highway-env environment underneath (its own
  keys: ``vehicles_count``, ``vehicles_density``, ``lanes_count``, ...).
- everything else is ours: sensor, frame rate, speeds, roadside content.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from flowmot.errors import InputError

# KITTI-like object sizes [m] (means of KITTI's training labels, rounded), with
# the relative spread used when drawing a size for a new object.
VEHICLE_TYPES: dict[str, dict[str, Any]] = {
    # category: probability of a moving vehicle being this type, l w h [m], shape for lidar_sim
    "Car": {"p": 0.80, "lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"},
    "Van": {"p": 0.13, "lwh": (5.1, 1.95, 2.2), "spread": 0.06, "shape": "van"},
    "Truck": {"p": 0.07, "lwh": (8.5, 2.5, 3.2), "spread": 0.10, "shape": "truck"},
}
# Tight urban layouts: IDM/MOBIL mishandle long trucks cutting in (measured crashes), so
# roundabout and intersection traffic has fewer and shorter trucks.
TOWN_VEHICLE_TYPES: dict[str, dict[str, Any]] = {
    "Car": {"p": 0.85, "lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"},
    "Van": {"p": 0.13, "lwh": (5.1, 1.95, 2.2), "spread": 0.06, "shape": "van"},
    "Truck": {"p": 0.02, "lwh": (6.5, 2.4, 3.0), "spread": 0.06, "shape": "truck"},
}
VRU_TYPES: dict[str, dict[str, Any]] = {
    "Pedestrian": {"lwh": (0.8, 0.65, 1.75), "spread": 0.08, "shape": "pedestrian",
                   "speed": (0.8, 1.8)},  # walking speed range [m/s]
    "Cyclist": {"lwh": (1.75, 0.6, 1.75), "spread": 0.06, "shape": "cyclist",
                "speed": (3.0, 6.5)},  # riding speed range [m/s]
}

DEFAULT_CONFIG: dict[str, Any] = {
    "lidar": "hdl64e",  # lidar_sim preset name
    "lidar_noise": True,  # range noise/dropout of the preset; False gives exact geometry
    "lidar_height": None,  # sensor height above the ground [m]; None = the preset's (1.73, KITTI)
    "lidar_offset_x": 0.0,  # sensor position ahead of the ego box centre [m]
    "frame_rate": 10.0,  # [Hz] scans per second = policy frequency; one step() = one scan
    "min_simulation_frequency": 10.0,  # [Hz] sim frequency = frame_rate * ceil(this / frame_rate)
    "duration": 10.0,  # [s] episode length (truncation)
    "speed_scale": 1.0,  # [] multiplies traffic target speeds and lane speed limits
    "ego_speed": None,  # [m/s] ego target speed (the IDM ego keeps to lane speed limits,
    # which speed_scale scales); None = the scenario's default * speed_scale
    "ego_controller": "idm",  # "idm" (autopilot, never crashes in practice) | "action" | "constant"
    "ego_lane_change": True,  # the IDM ego may change lanes (MOBIL)
    "vehicle_types": VEHICLE_TYPES,
    "parked_vehicles": True,  # parked cars along the road edges (static, labelled)
    "parked_density": 0.35,  # [] fraction of 7 m roadside slots holding a parked car
    "parked_gap": 0.6,  # [m] from the road edge to the parked car's side
    "guard_rails": True,  # barriers along the road edges, outside the parked cars (unlabelled)
    "guard_rail_offset": 5.0,  # [m] from the road edge to the rail
    "guard_rail_height": 0.8,  # [m]
    "buildings": True,  # box buildings set back from the road edges (unlabelled structures)
    "building_setback": 10.0,  # [m] from the road edge to the facade
    "building_density": 0.6,  # [] fraction of 18 m frontage slots holding a building
    "roadside_clutter": True,  # raised sidewalks, poles, signs, trees, hedges (unlabelled)
    "terrain_roughness": 0.02,  # [m] sd of the ground's bumps (lidar_sim.Terrain); 0 = none
    "terrain_undulation": 0.12,  # [m] sd of the ground's long swell (~10 m); 0 = none
    "terrain_verge": 0.2,  # [m] sd of the verges' height beyond the sidewalks (lawns, banks,
    # lots; with roadside_clutter); 0 = none
    "terrain_camber": 0.0,  # [m/m] fall each side of a straight two-way road's crown; 0 = none
    "pedestrians": 6,  # [] scripted pedestrians walking along the roadside
    "crossing_pedestrians": 0,  # [] scripted pedestrians crossing the road ahead of the ego
    "cyclists": 3,  # [] scripted cyclists riding on the road shoulder
    "vru_range": 120.0,  # [m] pedestrians/cyclists are placed within this distance of the ego
    "max_range": 120.0,  # [m] objects farther than this from the sensor are not labelled
    "traffic": {},  # passed to the highway-env environment (shallow update)
    # --- what step() returns (docs/rl.md)
    "observation": "points",  # "points" | "bev" | "truth" (envs.observation); "tracks": flowmot.rl
    "cast_scan": None,  # cast the LiDAR every step; None = when the observation needs it
    # (points, bev); otherwise the scan is cast on demand by labels() and render()
    "objects_count": 8,  # [] K nearest objects in the truth/tracks rows (plus the ego row)
    "objects_range": 100.0,  # [m] objects farther than this are absent from the rows
    "objects_normalize": True,  # rows scaled to [-1, 1] (x, y / objects_range; v / 40 m/s)
    "bev_range": 40.0,  # [m] half extent of the bev image around the ego
    "bev_cells": 64,  # [] bev image width and height in cells
}

# Overrides of the RL-facing ids (flowmot/<Scenario>Drive-v0): the action drives the
# ego, highway-env's reward, a crash ends the episode, object rows observed.
DRIVE_OVERRIDES: dict[str, Any] = {
    "ego_controller": "action",
    "observation": "truth",
    "duration": 20.0,
}


def env_names() -> list[str]:
    """Scenario names accepted by :func:`make_config`."""
    from envs.scenarios import SCENARIOS

    return list(SCENARIOS)


def make_config(env_name: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Full configuration of scenario ``env_name`` (its class's ``default_config()``)
    with the user's ``overrides``.

    Raises:
        InputError: unknown scenario or key, or an unusable value.
    """
    from envs.scenarios import SCENARIOS

    if env_name not in SCENARIOS:
        raise InputError(f"unknown env {env_name!r}; valid: {', '.join(env_names())}")
    return SCENARIOS[env_name].make_config(overrides)


def merge_config(*layers: dict[str, Any] | None) -> dict[str, Any]:
    """:data:`DEFAULT_CONFIG` updated by each layer in turn: ``traffic`` is merged one
    level deep, other keys are replaced (deep copies). Values are not checked.

    Raises:
        InputError: a key that is not in :data:`DEFAULT_CONFIG`.
    """
    config = copy.deepcopy(DEFAULT_CONFIG)
    for layer in layers:
        for key, value in (layer or {}).items():
            if key not in DEFAULT_CONFIG:
                raise InputError(
                    f"unknown config key {key!r}; valid: {', '.join(sorted(DEFAULT_CONFIG))}"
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
    from envs.observation import OBSERVATION_MODES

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
