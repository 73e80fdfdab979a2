"""Gymnasium environments: highway-env traffic seen by a ray-cast LiDAR.

Importing the package registers (idempotently) under the ``flowmot``
namespace, from our own mapping :data:`ENV_IDS` (id -> scenario class):

===================================== ==============================================
id                                    scenario
===================================== ==============================================
``flowmot/HighwayLidar-v0``           4-lane straight highway, dense IDM traffic
``flowmot/MergeLidar-v0``             highway with an on-ramp merging in
``flowmot/RoundaboutLidar-v0``        roundabout (curved roads, real yaw rates)
``flowmot/IntersectionLidar-v0``      4-way junction, crossing traffic
``flowmot/TwoWayLidar-v0``            two-lane road with oncoming traffic
``flowmot/<Scenario>Drive-v0``        the same five for RL: the action drives the ego,
                                      highway-env's reward, crash ends the episode,
                                      ``truth`` object rows observed (docs/rl.md)
===================================== ==============================================

``flowmot.rl`` adds ``flowmot/<Scenario>DriveTracks-v0``: the Drive envs observed
through a tracker (the ``tracks`` mode).

Example:
    >>> import gymnasium as gym, envs
    >>> env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16"})
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

_SCENARIO_NAMES = {"highway": "Highway", "merge": "Merge", "roundabout": "Roundabout",
                   "intersection": "Intersection", "two-way": "TwoWay", "city": "City"}

# data/perception ids: IDM autopilot ego, points observation (flowmot simulate's setting)
ENV_IDS: dict[str, str] = {
    f"flowmot/{name}Lidar-v0": f"envs.scenarios:{name}LidarEnv"
    for name in _SCENARIO_NAMES.values()
}
# RL-facing ids: the action drives the ego
DRIVE_IDS: dict[str, str] = {
    f"flowmot/{name}Drive-v0": f"envs.scenarios:{name}DriveEnv"
    for name in _SCENARIO_NAMES.values()
}
# scenario name (flowmot simulate --env) -> data id, and -> RL id
SCENARIO_IDS: dict[str, str] = {s: f"flowmot/{n}Lidar-v0" for s, n in _SCENARIO_NAMES.items()}
DRIVE_SCENARIO_IDS: dict[str, str] = {s: f"flowmot/{n}Drive-v0"
                                      for s, n in _SCENARIO_NAMES.items()}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` and :data:`DRIVE_IDS` not registered yet."""
    for env_id, entry_point in {**ENV_IDS, **DRIVE_IDS}.items():
        if env_id in registry:
            continue
        register(id=env_id, entry_point=entry_point, disable_env_checker=True)


def make_lidar_env(scenario: str, config: dict | None = None, render_mode: str | None = None,
                   drive: bool = False):
    """The unwrapped env of a scenario name (see :func:`envs.scenarios.make_lidar_env`)."""
    from envs.scenarios import make_lidar_env as make

    return make(scenario, config, render_mode, drive)


register_envs()

__all__ = ["DRIVE_IDS", "DRIVE_SCENARIO_IDS", "ENV_IDS", "SCENARIO_IDS", "make_lidar_env",
           "register_envs"]
