"""Gymnasium environments: highway-env traffic seen by a ray-cast LiDAR.

Importing the package registers (idempotently) under the ``flowmot``
namespace:

=============================== ==============================================
id                              scenario
=============================== ==============================================
``flowmot/HighwayLidar-v0``     4-lane straight highway, dense IDM traffic
``flowmot/MergeLidar-v0``       highway with an on-ramp merging in
``flowmot/RoundaboutLidar-v0``  roundabout (curved roads, real yaw rates)
``flowmot/IntersectionLidar-v0`` 4-way junction, crossing traffic
``flowmot/TwoWayLidar-v0``      two-lane road with oncoming traffic
=============================== ==============================================

Example:
    >>> import gymnasium as gym, envs
    >>> env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16"})
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS: dict[str, str] = {
    "flowmot/HighwayLidar-v0": "highway",
    "flowmot/MergeLidar-v0": "merge",
    "flowmot/RoundaboutLidar-v0": "roundabout",
    "flowmot/IntersectionLidar-v0": "intersection",
    "flowmot/TwoWayLidar-v0": "two-way",
}
SCENARIO_IDS: dict[str, str] = {scenario: env_id for env_id, scenario in ENV_IDS.items()}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` that is not registered yet."""
    for env_id, scenario in ENV_IDS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point="envs.lidar_env:LidarTrafficEnv",
            kwargs={"env": scenario},
            disable_env_checker=True,
        )


register_envs()

__all__ = ["ENV_IDS", "SCENARIO_IDS", "register_envs"]
