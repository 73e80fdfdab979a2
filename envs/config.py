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
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

import numpy as np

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


MAX_SUBSTEPS = 100  # simulation steps per scan: more is a mistake (or hours per episode)


@dataclass(frozen=True)
class Key:
    """What one config key accepts: its kind, range and unit.

    ``kind`` is ``bool``, ``int`` (integers only: 2.7 is refused, not truncated),
    ``float`` (finite reals), ``str``, ``"choice"`` (one of ``choices``),
    ``"mapping"`` or ``"vehicle_types"``. ``optional``: None is accepted too
    (what None means is in ``doc``).
    """

    kind: Any
    low: float | None = None
    high: float | None = None
    unit: str = ""
    doc: str = ""
    choices: tuple = ()
    optional: bool = False
    low_open: bool = False  # ``low`` itself is refused

    def describe(self) -> str:
        """The accepted values in words: ``a number in [0, 1] m``, ``one of a, b``."""
        if self.kind == "choice":
            text = "one of " + ", ".join(map(repr, self.choices)) + f" ({self.doc})"
        elif self.kind in (int, float):
            noun = "an integer" if self.kind is int else "a finite number"
            opening = "(" if self.low_open else "["
            text = f"{noun} in {opening}{_num(self.low)}, {_num(self.high)}]"
            text += f" {self.unit}" if self.unit else ""
        else:
            text = {bool: "True or False", str: "a string", "mapping": "a mapping",
                    "vehicle_types": "a mapping category -> {p, lwh, spread, shape}"}[self.kind]
        return text + (" or None" if self.optional else "")


def _num(value: float | None) -> str:
    return "inf" if value is None else f"{value:g}"


# Every key of LidarTrafficEnv.default_config() (the defaults and their comments are there).
CONFIG_KEYS: dict[str, Key] = {
    "lidar": Key(str, doc="lidar_sim preset name"),
    "lidar_noise": Key(bool, doc="the preset's range noise and dropout; False: exact geometry"),
    "lidar_height": Key(float, 0.3, 5.0, "m", "sensor above the ground (None: the preset's)",
                        optional=True),
    "lidar_offset_x": Key(float, -10.0, 10.0, "m", "sensor ahead of the ego box centre"),
    "frame_rate": Key(float, 0.1, 100.0, "Hz", "scans per second = policy frequency"),
    "min_simulation_frequency": Key(float, 1.0, 100.0, "Hz",
                                    "the simulation runs at the smallest multiple of "
                                    "frame_rate at least this"),
    "duration": Key(float, 0.0, 1e5, "s", "episode length (truncation)", low_open=True),
    "speed_scale": Key(float, 0.0, 4.0, "", "multiplies traffic target speeds and lane "
                       "speed limits", low_open=True),
    "ego_speed": Key(float, 0.0, 60.0, "m/s", "ego target speed (None: the scenario's * "
                     "speed_scale)", optional=True),
    "ego_controller": Key("choice", doc="who drives the ego", choices=("idm", "action",
                                                                       "constant")),
    "ego_lane_change": Key(bool, doc="the IDM ego may change lanes (MOBIL)"),
    "vehicle_types": Key("vehicle_types", doc="category -> p ([0, 1], summing to > 0), lwh [m], "
                         "spread (relative sd of the size), shape (lidar_sim)"),
    "parked_vehicles": Key(bool, doc="parked cars along the road edges"),
    "parked_density": Key(float, 0.0, 1.0, "", "fraction of 7 m roadside slots with a car"),
    "parked_gap": Key(float, 0.0, 5.0, "m", "road edge to the parked car's side"),
    "guard_rails": Key(bool, doc="barriers along the road edges"),
    "guard_rail_offset": Key(float, 0.0, 50.0, "m", "road edge to the rail"),
    "guard_rail_height": Key(float, 0.1, 3.0, "m", "rail height"),
    "buildings": Key(bool, doc="box buildings set back from the road edges"),
    "building_setback": Key(float, 0.0, 100.0, "m", "road edge to the facade"),
    "building_density": Key(float, 0.0, 1.0, "", "fraction of 18 m frontage slots built"),
    "building_frontage_min": Key(float, 2.0, 18.0, "m", "a building's frontage, drawn uniform"),
    "building_frontage_max": Key(float, 2.0, 18.0, "m", "(at most the 18 m slot)"),
    "roadside_clutter": Key(bool, doc="sidewalks, poles, signs, trees, hedges"),
    "garden_walls": Key(float, 0.0, 1.0, "", "fraction of 5 m slots behind the sidewalk "
                        "holding a garden wall (with roadside_clutter)"),
    "terrain_roughness": Key(float, 0.0, 0.3, "m", "sd of the ground's bumps (~1 m)"),
    "terrain_undulation": Key(float, 0.0, 0.3, "m", "sd of the ground's swell (~10 m)"),
    "terrain_verge": Key(float, 0.0, 0.3, "m", "sd of the verges' height"),
    "terrain_camber": Key(float, 0.0, 0.05, "m/m", "fall each side of a two-way road's crown"),
    "pedestrians": Key(int, 0, 100, "", "pedestrians walking along the roadside"),
    "crossing_pedestrians": Key(int, 0, 100, "", "pedestrians crossing ahead of the ego"),
    "cyclists": Key(int, 0, 100, "", "cyclists on the road shoulder"),
    "vru_range": Key(float, 1.0, 500.0, "m", "pedestrians/cyclists are placed within this "
                     "distance of the ego"),
    "max_range": Key(float, 0.0, 1000.0, "m", "farther objects are not labelled",
                     low_open=True),
    "traffic": Key("mapping", doc="highway-env config keys of the scenario's class"),
    "observation": Key("choice", doc="what step() returns; tracks: flowmot.rl wraps truth",
                       choices=OBSERVATION_MODES),
    "cast_scan": Key(bool, doc="cast every step (None: when the observation needs it)",
                     optional=True),
    "objects_count": Key(int, 1, 256, "", "K nearest objects in the truth/tracks rows"),
    "objects_range": Key(float, 0.0, 1000.0, "m", "farther objects are absent from the rows",
                         low_open=True),
    "objects_normalize": Key(bool, doc="rows scaled to [-1, 1]; False: metres and m/s"),
    "bev_range": Key(float, 0.0, 500.0, "m", "half extent of the bev image",
                     low_open=True),
    "bev_cells": Key(int, 1, 2048, "", "bev image width and height in cells"),
}
# highway-env keys under ``traffic``: the ones the env sets itself, and ranges of the
# ones a scenario's traffic is usually tuned by (the rest keep highway-env's types).
TRAFFIC_OWNED = {"simulation_frequency": "frame_rate and min_simulation_frequency",
                 "policy_frequency": "frame_rate", "duration": "duration",
                 "other_vehicles_type": "the scenario class (npc_class)",
                 "offscreen_rendering": "the env (always True)",
                 "controlled_vehicles": "the env (one ego)"}
TRAFFIC_KEYS: dict[str, Key] = {
    "lanes_count": Key(int, 1, 8, "", "lanes of the highway"),
    "vehicles_count": Key(int, 0, 200, "", "vehicles placed at reset"),
    "vehicles_density": Key(float, 0.0, 10.0, "", "highway-env's spacing factor",
                            low_open=True),
    "initial_lane_id": Key(int, 0, 7, "", "the ego's lane (None: random)", optional=True),
    "initial_vehicle_count": Key(int, 0, 200, "", "vehicles placed at reset"),
    "spawn_probability": Key(float, 0.0, 1.0, "", "chance of a new vehicle each step"),
    "ego_spacing": Key(float, 0.0, 10.0, "", "highway-env's spacing of the ego",
                       low_open=True),
}


def check_value(name: str, key: Key, value: Any) -> None:
    """Raise if ``value`` is not what ``key`` accepts.

    Raises:
        InputError: ``<name> must be <what it accepts>, got <value>``.
    """
    if value is None and key.optional:
        return
    if not _accepts(key, value):
        raise InputError(f"config key {name!r} must be {key.describe()}, got {value!r}")


def _accepts(key: Key, value: Any) -> bool:
    kind = key.kind
    if kind == "choice":
        return isinstance(value, str) and value in key.choices
    if kind is bool:
        return isinstance(value, bool | np.bool_)
    if kind is str:
        return isinstance(value, str)
    if kind in ("mapping", "vehicle_types"):
        return isinstance(value, Mapping)
    if isinstance(value, bool | np.bool_) or not isinstance(value, Real):
        return False
    if kind is int and not isinstance(value, Integral):
        return False
    number = float(value)
    if not math.isfinite(number):
        return False
    low_ok = key.low is None or (number > key.low if key.low_open else number >= key.low)
    return low_ok and (key.high is None or number <= key.high)


def merge_config(base: dict[str, Any], *layers: Mapping[str, Any] | None) -> dict[str, Any]:
    """``base`` updated by each layer in turn: ``traffic`` is merged one level deep,
    other keys are replaced (deep copies). Values are not checked.

    Raises:
        InputError: a layer that is not a mapping, a key that is not in ``base``, or a
            ``traffic`` that is not a mapping.
    """
    config = copy.deepcopy(base)
    for layer in layers:
        if layer is None:
            continue
        if not isinstance(layer, Mapping):
            raise InputError(f"the env config must be a mapping of keys to values, got "
                             f"{type(layer).__name__} {layer!r:.60}")
        for key, value in layer.items():
            if key not in base:
                raise InputError(
                    f"unknown config key {key!r}; valid: {', '.join(sorted(base))}"
                )
            if key == "traffic":
                check_value("traffic", CONFIG_KEYS["traffic"], value)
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
        InputError: a rate outside :data:`CONFIG_KEYS`' ranges, more than
            :data:`MAX_SUBSTEPS` sub-steps, or a frame rate whose ratio highway-env's
            floor division would truncate.
    """
    check_value("frame_rate", CONFIG_KEYS["frame_rate"], frame_rate)
    check_value("min_simulation_frequency", CONFIG_KEYS["min_simulation_frequency"],
                min_frequency)
    substeps = max(1, math.ceil(min_frequency / frame_rate - 1e-9))
    if substeps > MAX_SUBSTEPS:
        raise InputError(
            f"config keys 'frame_rate' {frame_rate:g} Hz and 'min_simulation_frequency' "
            f"{min_frequency:g} Hz need {substeps} simulation steps per scan; at most "
            f"{MAX_SUBSTEPS} (raise frame_rate or lower min_simulation_frequency)")
    sim = frame_rate * substeps
    if int(sim // frame_rate) != substeps:
        raise InputError(
            f"frame rate {frame_rate} Hz: simulation frequency {sim} Hz is not an exact "
            f"multiple in floating point; use a rate like 10, 5, 2.5, 2 or 1 Hz"
        )
    return float(sim), substeps


def validate_config(config: Mapping[str, Any],
                    traffic_defaults: Mapping[str, Any] | None = None) -> None:
    """Check every value of a full configuration against :data:`CONFIG_KEYS`, the
    ``traffic`` keys against :data:`TRAFFIC_KEYS` and, when given, the scenario's
    highway-env defaults (known keys, their types).

    Raises:
        InputError: naming the key and the values it accepts.
    """
    for name, key in CONFIG_KEYS.items():
        check_value(name, key, config[name])
    simulation_frequency(config["frame_rate"], config["min_simulation_frequency"])
    if config["building_frontage_min"] > config["building_frontage_max"]:
        raise InputError(f"config key 'building_frontage_min' must be at most "
                         f"building_frontage_max ({config['building_frontage_max']:g}), "
                         f"got {config['building_frontage_min']:g}")
    _check_vehicle_types(config["vehicle_types"])
    _check_traffic(config["traffic"], traffic_defaults, config.get("env", ""))


def _check_vehicle_types(types: Mapping[str, Any]) -> None:
    size = Key(float, 0.0, 30.0, "m", low_open=True)
    for category, spec in types.items():
        where = f"vehicle_types[{category!r}]"
        if not isinstance(spec, Mapping) or set(spec) != {"p", "lwh", "spread", "shape"}:
            raise InputError(f"config key {where!r} must be a mapping with keys lwh, p, shape, "
                             f"spread, got {spec!r}")
        check_value(f"{where}['p']", Key(float, 0.0, 1.0), spec["p"])
        check_value(f"{where}['spread']", Key(float, 0.0, 0.5), spec["spread"])
        check_value(f"{where}['shape']", Key(str), spec["shape"])
        lwh = spec["lwh"]
        if isinstance(lwh, str) or not hasattr(lwh, "__len__") or len(lwh) != 3:
            raise InputError(f"config key {where + '[lwh]'!r} must be 3 sizes (l, w, h) in "
                             f"(0, 30] m, got {lwh!r}")
        for value in lwh:
            check_value(f"{where}['lwh']", size, value)
    if not sum(float(spec["p"]) for spec in types.values()) > 0:
        raise InputError("config key 'vehicle_types': probabilities must add up to more than 0")


def _check_traffic(traffic: Mapping[str, Any], defaults: Mapping[str, Any] | None,
                   scenario: str) -> None:
    for name, value in traffic.items():
        where = f"traffic.{name}"
        if name in TRAFFIC_OWNED:
            raise InputError(f"config key {where!r} is set by {TRAFFIC_OWNED[name]}; "
                             f"remove it from traffic")
        if defaults is not None and name not in defaults:
            valid = sorted(set(defaults) - set(TRAFFIC_OWNED))
            raise InputError(f"unknown config key {where!r} for scenario {scenario!r} "
                             f"(its highway-env class); valid: {', '.join(valid)}")
        if name in TRAFFIC_KEYS:
            check_value(where, TRAFFIC_KEYS[name], value)
        elif defaults is not None:
            _check_like(where, defaults[name], value)
    lane, lanes = traffic.get("initial_lane_id"), traffic.get("lanes_count")
    if lane is not None and lanes is not None and lane >= lanes:
        raise InputError(f"config key 'traffic.initial_lane_id' must be below "
                         f"traffic.lanes_count ({lanes}), got {lane}")


def _check_like(name: str, default: Any, value: Any) -> None:
    """A highway-env key without a range of ours: the kind of highway-env's default."""
    if isinstance(default, bool):
        check_value(name, Key(bool), value)
    elif isinstance(default, int | float):
        check_value(name, Key(float, -1e6, 1e6), value)
    elif isinstance(default, str):
        check_value(name, Key(str, optional=True), value)
    elif isinstance(default, Mapping):
        check_value(name, Key("mapping"), value)
