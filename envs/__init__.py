"""Gymnasium environments: highway-env traffic seen by a ray-cast LiDAR.

Importing the package registers (idempotently) under the ``flowmot``
namespace every id of :mod:`envs.scenarios`' table (:data:`ENV_IDS`,
:data:`DRIVE_IDS`: id -> scenario class):

===================================== ==============================================
id                                    scenario
===================================== ==============================================
``flowmot/HighwayLidar-v0``           4-lane straight highway, dense IDM traffic
``flowmot/MergeLidar-v0``             highway with an on-ramp merging in
``flowmot/RoundaboutLidar-v0``        roundabout (curved roads, real yaw rates)
``flowmot/IntersectionLidar-v0``      4-way junction, crossing traffic
``flowmot/TwoWayLidar-v0``            two-lane road with oncoming traffic
``flowmot/CityLidar-v0``              city street: signalised junctions, parked cars,
                                      pedestrians, cyclists (docs/city.md)
``flowmot/<Scenario>Drive-v0``        the same six for RL: the action drives the ego,
                                      highway-env's reward, crash ends the episode,
                                      ``truth`` object rows observed (docs/rl.md)
===================================== ==============================================

``flowmot.rl`` adds ``flowmot/<Scenario>DriveTracks-v0``: the Drive envs observed
through a tracker (the ``tracks`` mode). In a process that has not imported
``envs`` (a vector env's worker), ``gym.make("envs:flowmot/HighwayLidar-v0")``
imports it first (gymnasium's ``module:id`` form).

Example:
    >>> import gymnasium as gym, envs
    >>> env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16"})
"""

from __future__ import annotations

from envs.scenarios import (
    DRIVE_IDS,
    DRIVE_SCENARIO_IDS,
    ENV_IDS,
    SCENARIO_IDS,
    SCENARIOS,
    env_names,
    make_config,
    make_lidar_env,
    register_envs,
)

register_envs()

__all__ = ["DRIVE_IDS", "DRIVE_SCENARIO_IDS", "ENV_IDS", "SCENARIOS", "SCENARIO_IDS",
           "env_names", "make_config", "make_lidar_env", "register_envs"]
