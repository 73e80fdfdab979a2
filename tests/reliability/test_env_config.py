"""Bad env configs through ``gym.make(id, config=...)``: one line naming the key and what
it accepts, before any simulation starts; never a raw error from highway-env or shapely,
never a hang, never a value silently truncated or used (the schema of
``envs.config.CONFIG_KEYS``)."""

from __future__ import annotations

import math

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.config import CONFIG_KEYS, TRAFFIC_KEYS
from envs.lidar_env import LidarTrafficEnv
from flowmot.errors import InputError
from tests.reliability.conftest import run_cli

NAN, INF = float("nan"), float("inf")
CAR = {"lwh": (4.2, 1.75, 1.55), "spread": 0.08, "shape": "car"}

# (case, config, what the one-line message must contain)
CASES = [
    # raw errors deep in highway-env, shapely or numpy before
    ("nan min_simulation_frequency", {"min_simulation_frequency": NAN},
     "'min_simulation_frequency' must be a finite number in [1, 100] Hz, got nan"),
    ("string speed_scale", {"speed_scale": "fast"}, "'speed_scale' must be a finite number"),
    ("string pedestrians", {"pedestrians": "6"}, "'pedestrians' must be an integer in [0, 100]"),
    ("string building_density", {"building_density": "dense"},
     "'building_density' must be a finite number in [0, 1]"),
    ("config not a mapping", ["lidar", "vlp16"], "the env config must be a mapping"),
    ("traffic not a mapping", {"traffic": [("vehicles_count", 3)]},
     "'traffic' must be a mapping"),
    ("inf speed_scale", {"speed_scale": INF}, "'speed_scale' must be a finite number in (0, 4]"),
    ("inf ego_speed", {"ego_speed": INF}, "'ego_speed' must be a finite number in [0, 60] m/s"),
    ("nan parked_gap", {"parked_gap": NAN}, "'parked_gap' must be a finite number in [0, 5] m"),
    ("zero lanes", {"traffic": {"lanes_count": 0}}, "'traffic.lanes_count' must be an integer"),
    ("negative vehicle-type probability",
     {"vehicle_types": {"Car": {"p": -0.2, **CAR}, "Van": {"p": 1.2, **CAR}}},
     "vehicle_types['Car']['p']\" must be a finite number in [0, 1]"),
    # hangs before: 10^7 - 10^8 simulation steps per env step
    ("frame_rate 1e-6", {"frame_rate": 1e-6}, "'frame_rate' must be a finite number in [0.1, 100]"),
    ("min_simulation_frequency 1e9", {"min_simulation_frequency": 1e9},
     "'min_simulation_frequency' must be a finite number in [1, 100] Hz"),
    ("1000 sub-steps a scan", {"frame_rate": 0.1, "min_simulation_frequency": 100.0},
     "need 1000 simulation steps per scan; at most 100"),
    # silently accepted before
    ("lidar_height -5", {"lidar_height": -5.0},
     "'lidar_height' must be a finite number in [0.3, 5] m"),
    ("lidar_height nan", {"lidar_height": NAN}, "'lidar_height' must be a finite number"),
    ("lidar_offset_x nan", {"lidar_offset_x": NAN}, "'lidar_offset_x' must be a finite number"),
    ("guard_rail_offset nan", {"guard_rail_offset": NAN}, "'guard_rail_offset' must be a finite"),
    ("vru_range -50", {"vru_range": -50.0}, "'vru_range' must be a finite number in [1, 500] m"),
    ("vehicles_count -3", {"traffic": {"vehicles_count": -3}},
     "'traffic.vehicles_count' must be an integer in [0, 200]"),
    ("pedestrians 2.7", {"pedestrians": 2.7},
     "'pedestrians' must be an integer in [0, 100], got 2.7"),
    # keys the env sets itself, or that this scenario's highway-env class does not have
    ("traffic.simulation_frequency", {"traffic": {"simulation_frequency": 5}},
     "'traffic.simulation_frequency' is set by frame_rate and min_simulation_frequency"),
    ("ego lane beyond the lanes", {"traffic": {"initial_lane_id": 4}},
     "'traffic.initial_lane_id' must be below traffic.lanes_count (4), got 4"),
    ("unknown traffic key", {"traffic": {"vehicle_count": 3}},
     "unknown config key 'traffic.vehicle_count' for scenario 'highway'"),
]


@pytest.mark.parametrize("config, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_env_config_is_one_line_naming_the_key(config, message):
    with pytest.raises(InputError) as error:
        gym.make("flowmot/HighwayLidar-v0", config=config)
    text = str(error.value)
    assert message in text
    assert "\n" not in text


def test_every_key_of_the_base_config_has_a_schema_entry_its_default_meets():
    defaults = LidarTrafficEnv.default_config()
    assert set(CONFIG_KEYS) == set(defaults)
    for name, key in CONFIG_KEYS.items():
        if key.kind in (int, float):
            assert key.unit is not None and key.low is not None and key.high is not None, name
            value = defaults[name]
            assert value is None or key.low <= value <= key.high, name
    for name, value in envs.SCENARIOS["intersection"].lidar.default_config()["traffic"].items():
        if name in TRAFFIC_KEYS:
            key = TRAFFIC_KEYS[name]
            assert key.low <= value <= key.high


@pytest.mark.parametrize("config", [{"pedestrians": 2.0 + 1e-9}, {"objects_count": True},
                                    {"frame_rate": "10"}, {"duration": -INF}])
def test_no_value_is_coerced(config):
    """A near-integer float, a bool for an integer, a numeric string: refused, not cast."""
    with pytest.raises(InputError, match=next(iter(config))):
        gym.make("flowmot/HighwayDrive-v0", config=config)


def test_the_edges_of_the_ranges_are_accepted():
    env = gym.make("flowmot/TwoWayDrive-v0", config={
        "lidar": "vlp16", "frame_rate": 1.0, "min_simulation_frequency": 100.0,
        "lidar_height": 0.3, "pedestrians": 0, "speed_scale": 4.0, "ego_speed": 0.0,
        "duration": 1.0})
    assert env.unwrapped.substeps == 100 and math.isclose(env.unwrapped.dt, 1.0)
    env.reset(seed=0)
    env.step(1)
    env.close()


def test_simulate_refuses_a_frame_rate_outside_the_range(tmp_path, capsys):
    code, _, err = run_cli(capsys, "simulate", "--out", tmp_path / "root", "--hz", "0.01",
                           "--sequences", "1", "--frames", "2", "--no-progress")
    assert code == 2
    assert err.count("\n") == 1 and "'frame_rate'" in err and "[0.1, 100] Hz" in err
    assert not (tmp_path / "root").exists()


# ------------------------------------------------------- as an RL researcher uses the envs
def test_raw_rows_lie_in_the_observation_space_and_pass_both_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("flowmot/HighwayDrive-v0", config={"lidar": "vlp16", "duration": 1.0,
                                                      "objects_normalize": False})
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=0)
    assert obs[0, 3] > 15.0  # metres per second, not scaled: the ego drives ~25 m/s
    assert env.observation_space.contains(obs)
    assert env.observation_space.high[1, 1] == 100.0  # objects_range [m]
    env.close()


FRESH = """
import sys
import gymnasium as gym

TINY = {"lidar": "vlp16", "duration": 0.3, "parked_vehicles": False, "buildings": False,
        "roadside_clutter": False, "pedestrians": 0, "cyclists": 0}


def make():
    return gym.make("envs:flowmot/TwoWayDrive-v0", config=TINY)


if __name__ == "__main__":
    assert "envs" not in sys.modules
    env = gym.make("envs:flowmot/HighwayLidar-v0", config=TINY)
    env.reset(seed=0)
    # a spawned worker starts bare: it imports envs through the id
    vec = gym.vector.AsyncVectorEnv([make], context="spawn")
    obs, _ = vec.reset(seed=0)
    obs, *_ = vec.step([1])
    vec.close()
    # make_vec hands the workers the registered spec, whose entry point imports envs
    vec = gym.make_vec("flowmot/MergeDrive-v0", num_envs=1, vectorization_mode="async",
                       vector_kwargs={"context": "spawn"}, config=TINY)
    vec.reset(seed=0)
    vec.close()
    print("fresh", obs.shape, env.unwrapped.scenario)
"""


def test_ids_make_in_a_fresh_process_and_spawned_vector_workers(tmp_path):
    """gymnasium 1.x reads no plugin entry points: ``envs:`` in the id imports ``envs``
    wherever the id is made (here: a process and a spawned worker that never did), and
    ``gym.make_vec`` with the plain id works once the parent imported ``envs``."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "fresh.py"
    script.write_text(FRESH)
    repo = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(repo)})
    assert done.returncode == 0, done.stderr[-2000:]
    assert "fresh (1, 9, 7) highway" in done.stdout


def test_intersection_drives_by_speed_only_and_ends_on_arrival():
    """docs/rl.md's Ids table: Discrete(3) SLOWER, IDLE, FASTER; arrival terminates."""
    env = gym.make("flowmot/IntersectionDrive-v0", config={
        "lidar": "vlp16", "pedestrians": 0, "cyclists": 0, "crossing_pedestrians": 0,
        "traffic": {"initial_vehicle_count": 0, "spawn_probability": 0.0}})
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.unwrapped.traffic.action_type.actions == {0: "SLOWER", 1: "IDLE", 2: "FASTER"}
    env.reset(seed=0)
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(2)
    assert terminated and not truncated and not info["crashed"]
    assert env.unwrapped.traffic.has_arrived(env.unwrapped.traffic.vehicle)
    assert info["time"] < 20.0  # before the 20 s truncation
    env.close()
