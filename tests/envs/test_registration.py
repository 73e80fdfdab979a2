"""Registration, config validation and gymnasium's env checker on every id."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from envs.config import simulation_frequency
from envs.scenarios import make_config
from flowmot.errors import InputError

FAST = {"lidar": "vlp16", "duration": 2.0}


def test_import_registers_every_id_idempotently():
    importlib.reload(envs)  # a second registration must not raise or duplicate
    envs.register_envs()
    ours = {**envs.ENV_IDS, **envs.DRIVE_IDS}
    for env_id in ours:
        assert env_id in gym.registry
    registered = {k for k in gym.registry if k.startswith("flowmot/")}
    # flowmot.rl adds the DriveTracks ids when a test imported it; nothing else is ours
    assert registered - set(ours) <= {k for k in registered if "DriveTracks" in k}
    assert len(ours) == 12


@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_points_observation_is_the_padded_scan(env_id):
    env = gym.make(env_id, config=FAST)
    obs, _ = env.reset(seed=0)
    labels = env.unwrapped.labels()
    assert env.observation_space.contains(obs)
    assert obs["count"].shape == (1,)  # 1-D, as SB3 needs
    assert obs["count"][0] == len(labels["lidar"]["points"]) > 1000
    np.testing.assert_array_equal(obs["points"][: obs["count"][0]], labels["lidar"]["points"])
    assert not obs["points"][obs["count"][0]:].any()
    env.close()


@pytest.mark.parametrize(
    "rate, expected",
    [(10.0, (10.0, 1)), (5.0, (10.0, 2)), (2.5, (10.0, 4)), (3.0, (12.0, 4)), (20.0, (20.0, 1))],
)
def test_simulation_frequency_is_an_integer_multiple(rate, expected):
    sim, substeps = simulation_frequency(rate, 10.0)
    assert (sim, substeps) == expected
    assert int(sim // rate) == substeps  # what highway-env computes


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan")])
def test_bad_frame_rate_is_an_input_error(rate):
    with pytest.raises(InputError, match="frame_rate"):
        make_config("highway", {"frame_rate": rate})


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(InputError, match="highway, merge, roundabout, intersection, two-way"):
        make_config("racetrack")
    with pytest.raises(InputError, match="unknown config key 'lanes'"):
        make_config("highway", {"lanes": 3})
    with pytest.raises(InputError, match="hdl64e"):
        gym.make("flowmot/HighwayLidar-v0", config={"lidar": "hdl65"})


def test_frame_rate_sets_the_step_duration():
    env = gym.make("flowmot/TwoWayLidar-v0", config={**FAST, "frame_rate": 2.5})
    env.reset(seed=1)
    u = env.unwrapped
    x0 = u.traffic.vehicle.position.copy()
    env.step(1)
    info = env.unwrapped.labels()
    assert info["time"] == pytest.approx(0.4)
    assert u.traffic.config["simulation_frequency"] == 10
    speed = u.traffic.vehicle.speed
    # ~0.4 s of driving at about the ego's speed
    assert np.linalg.norm(u.traffic.vehicle.position - x0) == pytest.approx(0.4 * speed, rel=0.1)


def test_rl_controlled_ego_follows_actions():
    config = {**FAST, "parked_vehicles": False,
              "traffic": {"vehicles_count": 3, "initial_lane_id": 1}}
    env = gym.make("flowmot/HighwayDrive-v0", config=config)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    u = env.unwrapped
    assert type(u.traffic.vehicle).__name__ == "MDPVehicle"
    y0 = u.traffic.vehicle.position[1]
    rewards = []
    for _ in range(15):
        _, reward, _, _, _ = env.step(0)  # LANE_LEFT: highway-env's lane id decreases
        rewards.append(reward)
    assert u.traffic.vehicle.lane_index[2] == 0
    assert u.traffic.vehicle.position[1] < y0  # highway-env y shrinks to the left ...
    assert any(r != 0 for r in rewards)  # highway-env's own reward is passed through


def test_the_docs_list_exactly_the_registered_scenarios():
    """docs/simulation.md's table, docs/rl.md's ``<S>`` list and the package docstring."""
    import re
    from pathlib import Path

    docs = Path(__file__).resolve().parents[2] / "docs"
    table = set(re.findall(r"^\| `(flowmot/\w+Lidar-v0)` \|",
                           (docs / "simulation.md").read_text(), flags=re.M))
    assert table == set(envs.ENV_IDS)
    titles = {env_id.split("/")[1].removesuffix("Lidar-v0") for env_id in envs.ENV_IDS}
    listed = re.search(r"`<S>` is one of ([\w, ]+)\.", (docs / "rl.md").read_text())
    assert set(re.split(r",\s*", listed.group(1))) == titles
    assert set(re.findall(r"``(flowmot/\w+Lidar-v0)``", envs.__doc__)) == set(envs.ENV_IDS)


def test_the_scenario_decorator_refuses_what_the_table_cannot_hold():
    from envs.lidar_env import LidarTrafficEnv
    from envs.scenarios import SCENARIOS, scenario

    before = dict(SCENARIOS)

    class Racetrack(LidarTrafficEnv):  # not <Title>LidarEnv: no id could be made
        scenario = "racetrack"
        traffic_path = "highway_env.envs.racetrack_env:RacetrackEnv"

    class SecondHighwayLidarEnv(LidarTrafficEnv):  # a name the table has
        scenario = "highway"
        traffic_path = "highway_env.envs.highway_env:HighwayEnv"

    with pytest.raises(TypeError, match="<Title>LidarEnv"):
        scenario(Racetrack)
    with pytest.raises(TypeError, match="exists already"):
        scenario(SecondHighwayLidarEnv)
    assert SCENARIOS == before
    for row in SCENARIOS.values():  # each twin: the data class with the Drive overrides
        assert issubclass(row.drive, row.lidar) and row.drive.scenario == row.name
        assert row.drive.default_config()["ego_controller"] == "action"
