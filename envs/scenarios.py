"""Scenarios: one :class:`~envs.lidar_env.LidarTrafficEnv` subclass each, HighwayEnv style.

A scenario names the highway-env environment underneath and overrides
``default_config()``. Each has a data/perception id (``flowmot/<Name>Lidar-v0``:
IDM autopilot ego, ``points`` observation, reward 0) and an RL-facing id
(``flowmot/<Name>Drive-v0``: the action drives highway-env's RL vehicle, its
reward, a crash ends the episode, ``truth`` rows observed). ``envs/__init__.py``
registers them from :data:`ENV_IDS`.
"""

from __future__ import annotations

from typing import Any

from envs.config import DRIVE_OVERRIDES, TOWN_VEHICLE_TYPES, merge_config
from envs.lidar_env import LidarTrafficEnv
from flowmot.errors import InputError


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


class MergeLidarEnv(LidarTrafficEnv):
    """Highway with an on-ramp merging in."""

    scenario = "merge"
    traffic_path = "highway_env.envs.merge_env:MergeEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {"roadside_clutter": False})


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


class TwoWayLidarEnv(LidarTrafficEnv):
    """Two-lane road with oncoming traffic."""

    scenario = "two-way"
    traffic_path = "highway_env.envs.two_way_env:TwoWayEnv"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), {"ego_lane_change": False, "cyclists": 4})


class DriveMixin:
    """RL-facing defaults (:data:`envs.config.DRIVE_OVERRIDES`) on top of a scenario."""

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return merge_config(super().default_config(), DRIVE_OVERRIDES)


class HighwayDriveEnv(DriveMixin, HighwayLidarEnv):
    """:class:`HighwayLidarEnv` for RL."""


class MergeDriveEnv(DriveMixin, MergeLidarEnv):
    """:class:`MergeLidarEnv` for RL."""


class RoundaboutDriveEnv(DriveMixin, RoundaboutLidarEnv):
    """:class:`RoundaboutLidarEnv` for RL."""


class IntersectionDriveEnv(DriveMixin, IntersectionLidarEnv):
    """:class:`IntersectionLidarEnv` for RL."""


class TwoWayDriveEnv(DriveMixin, TwoWayLidarEnv):
    """:class:`TwoWayLidarEnv` for RL."""


from envs.city import CityDriveEnv, CityLidarEnv  # noqa: E402 (its own module)

SCENARIOS: dict[str, type[LidarTrafficEnv]] = {
    cls.scenario: cls for cls in (HighwayLidarEnv, MergeLidarEnv, RoundaboutLidarEnv,
                                  IntersectionLidarEnv, TwoWayLidarEnv, CityLidarEnv)
}
DRIVE_SCENARIOS: dict[str, type[LidarTrafficEnv]] = {
    cls.scenario: cls for cls in (HighwayDriveEnv, MergeDriveEnv, RoundaboutDriveEnv,
                                  IntersectionDriveEnv, TwoWayDriveEnv, CityDriveEnv)
}


def make_lidar_env(scenario: str, config: dict[str, Any] | None = None,
                   render_mode: str | None = None, drive: bool = False) -> LidarTrafficEnv:
    """The env of a scenario name (``flowmot simulate --env``), unwrapped.

    Args:
        drive: the RL-facing class (``<Name>Drive``) instead of the data one.

    Raises:
        InputError: unknown scenario (the message lists the valid ones).
    """
    table = DRIVE_SCENARIOS if drive else SCENARIOS
    if scenario not in table:
        raise InputError(f"unknown env {scenario!r}; valid: {', '.join(table)}")
    return table[scenario](config=config, render_mode=render_mode)
