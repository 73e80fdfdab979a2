"""Scenarios: the table of every scenario, its gymnasium ids and its lookups.

A scenario is one :class:`~envs.lidar_env.LidarTrafficEnv` subclass (HighwayEnv
style): it names the highway-env environment underneath (``traffic_path``) and
overrides ``default_config()``. The :func:`scenario` decorator adds it to
:data:`SCENARIOS` with its RL-facing twin, made here:

- ``flowmot/<Title>Lidar-v0`` (data/perception; ``<Title>LidarEnv``): IDM
  autopilot ego, ``points`` observation, reward 0 (``flowmot simulate``'s setting);
- ``flowmot/<Title>Drive-v0`` (RL; ``<Title>DriveEnv``): :data:`DRIVE_OVERRIDES`
  on top: the action drives highway-env's RL vehicle, its reward, a crash ends the
  episode, ``truth`` rows observed (docs/rl.md).

``<Title>`` is the class name without ``LidarEnv``. Adding a scenario is writing one
decorated class in this module, above the id tables at its end.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from gymnasium.envs.registration import register, registry

from envs.city import CityLidarEnv
from envs.config import merge_config
from envs.lidar_env import LidarTrafficEnv
from flowmot.errors import InputError

NAMESPACE = "flowmot"  # gymnasium namespace of every id
ID_VERSION = "v0"

# Overrides of the RL-facing twins: the action drives the ego, highway-env's reward,
# a crash ends the episode, object rows observed.
DRIVE_OVERRIDES: dict[str, Any] = {
    "ego_controller": "action",
    "observation": "truth",
    "duration": 20.0,  # [s]
}
# Tight urban layouts: IDM/MOBIL mishandle long trucks cutting in (measured crashes), so
# roundabout and intersection traffic has fewer and shorter trucks (lwh [m]).
TOWN_VEHICLE_TYPES: dict[str, dict[str, Any]] = {
    "Car": {"p": 0.85, "lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"},
    "Van": {"p": 0.13, "lwh": (5.1, 1.95, 2.2), "spread": 0.06, "shape": "van"},
    "Truck": {"p": 0.02, "lwh": (6.5, 2.4, 3.0), "spread": 0.06, "shape": "truck"},
}


@dataclass(frozen=True)
class Scenario:
    """One row of :data:`SCENARIOS`: a scenario name and its two classes."""

    name: str  # ``flowmot simulate --env``
    lidar: type[LidarTrafficEnv]  # data/perception class
    drive: type[LidarTrafficEnv]  # RL-facing twin

    @property
    def title(self) -> str:
        """The id's scenario part: ``HighwayLidarEnv`` -> ``Highway``."""
        return self.lidar.__name__.removesuffix("LidarEnv")

    @property
    def lidar_id(self) -> str:
        return f"{NAMESPACE}/{self.title}Lidar-{ID_VERSION}"

    @property
    def drive_id(self) -> str:
        return f"{NAMESPACE}/{self.title}Drive-{ID_VERSION}"


SCENARIOS: dict[str, Scenario] = {}


class DriveMixin:
    """RL-facing defaults (:data:`DRIVE_OVERRIDES`) on top of a scenario."""

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), DRIVE_OVERRIDES)


def scenario(lidar: type[LidarTrafficEnv]) -> type[LidarTrafficEnv]:
    """Class decorator: add ``<Title>LidarEnv`` and its twin ``<Title>DriveEnv`` (made
    here, a module attribute beside it, so ids' entry points import and pickle it) to
    :data:`SCENARIOS` under ``lidar.scenario``."""
    name = lidar.__name__
    if not (name.endswith("LidarEnv") and lidar.scenario and lidar.traffic_path):
        raise TypeError(f"{name}: a scenario class is named <Title>LidarEnv and sets "
                        f"scenario and traffic_path")
    if lidar.scenario in SCENARIOS:
        raise TypeError(f"{name}: scenario {lidar.scenario!r} exists already")
    twin_name = name.removesuffix("LidarEnv") + "DriveEnv"
    twin = type(twin_name, (DriveMixin, lidar), {
        "__module__": lidar.__module__, "__qualname__": twin_name,
        "__doc__": f":class:`{name}` for RL (:data:`DRIVE_OVERRIDES`)."})
    setattr(sys.modules[lidar.__module__], twin_name, twin)
    SCENARIOS[lidar.scenario] = Scenario(lidar.scenario, lidar, twin)
    return lidar


@scenario
class HighwayLidarEnv(LidarTrafficEnv):
    """4-lane straight highway, dense IDM traffic."""

    scenario = "highway"
    traffic_path = "highway_env.envs.highway_env:HighwayEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {
            "traffic": {"lanes_count": 4, "vehicles_count": 30, "vehicles_density": 1.4},
            "roadside_clutter": False,  # no sidewalks, trees or street lights on a highway
        })


@scenario
class MergeLidarEnv(LidarTrafficEnv):
    """Highway with an on-ramp merging in."""

    scenario = "merge"
    traffic_path = "highway_env.envs.merge_env:MergeEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {"roadside_clutter": False})


@scenario
class RoundaboutLidarEnv(LidarTrafficEnv):
    """Roundabout: curved roads, real yaw rates."""

    scenario = "roundabout"
    traffic_path = "highway_env.envs.roundabout_env:RoundaboutEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {
            "parked_density": 0.2, "cyclists": 2, "ego_lane_change": False,
            "vehicle_types": TOWN_VEHICLE_TYPES,
        })


@scenario
class IntersectionLidarEnv(LidarTrafficEnv):
    """4-way junction with crossing traffic and crossing pedestrians."""

    scenario = "intersection"
    traffic_path = "highway_env.envs.intersection_env:IntersectionEnv"
    # its own NPC class: intersection-v0 rewrites its vehicle class's IDM constants
    npc_class = "envs.traffic.IntersectionIDMVehicle"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {
            "guard_rails": False, "vehicle_types": TOWN_VEHICLE_TYPES,
            "crossing_pedestrians": 2, "traffic": {"spawn_probability": 0.6},
        })


@scenario
class TwoWayLidarEnv(LidarTrafficEnv):
    """Two-lane road with oncoming traffic."""

    scenario = "two-way"
    traffic_path = "highway_env.envs.two_way_env:TwoWayEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {"ego_lane_change": False, "cyclists": 4})


scenario(CityLidarEnv)  # the city street, in its own module (envs.city)


# ------------------------------------------------ lookups (scenario classes go above)
def _entry_point(cls: type) -> str:
    return f"{cls.__module__}:{cls.__name__}"


# data/perception ids (IDM autopilot ego, points observation) and RL-facing ids ->
# entry point; scenario name (flowmot simulate --env) -> data id, and -> RL id
ENV_IDS: dict[str, str] = {s.lidar_id: _entry_point(s.lidar) for s in SCENARIOS.values()}
DRIVE_IDS: dict[str, str] = {s.drive_id: _entry_point(s.drive) for s in SCENARIOS.values()}
SCENARIO_IDS: dict[str, str] = {s.name: s.lidar_id for s in SCENARIOS.values()}
DRIVE_SCENARIO_IDS: dict[str, str] = {s.name: s.drive_id for s in SCENARIOS.values()}


def env_names() -> list[str]:
    """Scenario names (``flowmot simulate --env``), in table order."""
    return list(SCENARIOS)


def scenario_class(name: str, drive: bool = False) -> type[LidarTrafficEnv]:
    """The class of scenario ``name``: the RL-facing twin with ``drive``.

    Raises:
        InputError: unknown scenario (the message lists the valid ones).
    """
    if name not in SCENARIOS:
        raise InputError(f"unknown env {name!r}; valid: {', '.join(SCENARIOS)}")
    row = SCENARIOS[name]
    return row.drive if drive else row.lidar


def make_config(name: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Full checked configuration of scenario ``name`` with the user's ``overrides``.

    Raises:
        InputError: unknown scenario or key, or an unusable value.
    """
    return scenario_class(name).make_config(overrides)


def make_lidar_env(name: str, config: dict[str, Any] | None = None,
                   render_mode: str | None = None, drive: bool = False) -> LidarTrafficEnv:
    """The env of a scenario name (``flowmot simulate --env``), unwrapped.

    Args:
        drive: the RL-facing twin (``<Title>Drive``) instead of the data class.

    Raises:
        InputError: unknown scenario (the message lists the valid ones).
    """
    return scenario_class(name, drive)(config=config, render_mode=render_mode)


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` and :data:`DRIVE_IDS` not registered yet."""
    for env_id, entry_point in {**ENV_IDS, **DRIVE_IDS}.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, disable_env_checker=True)
