"""RL readiness: the checkers, vector envs, action validation, the gymnasium lifecycle, the
observation modes and their frame conventions, and the labels accessor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from highway_env.envs.highway_env import HighwayEnv
from highway_env.vehicle.kinematics import Vehicle
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs import make_lidar_env
from envs.observation import bev_image, object_rows
from flowmot.errors import InputError
from tests.envs.test_frames import _place

FAST = {"lidar": "vlp16", "duration": 2.0}
QUIET = {
    "lidar": "vlp16", "lidar_noise": False, "ego_controller": "constant",
    "parked_vehicles": False, "guard_rails": False, "buildings": False, "pedestrians": 0,
    "cyclists": 0, "crossing_pedestrians": 0,
    "traffic": {"vehicles_count": 1, "initial_lane_id": 1},
    "objects_normalize": False,
}  # fmt: skip


@pytest.mark.parametrize("env_id", sorted({**envs.ENV_IDS, **envs.DRIVE_IDS}))
def test_gymnasium_and_sb3_checkers_pass(env_id):
    env = gym.make(env_id, config=FAST)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("mode", ["bev", "truth"])
def test_checkers_pass_in_every_envs_mode(mode):
    env = gym.make("flowmot/MergeLidar-v0", config={**FAST, "observation": mode})
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)


def _make(env_id, config):
    def thunk():
        import envs  # noqa: F401  (registers in a worker process)

        return gym.make(env_id, config=config)
    return thunk


def _spawned(env_fns):
    """AsyncVectorEnv with spawned workers: a forked worker inherits Embree's thread pool
    from a parent that has cast scans, without its threads, and can hang in its first cast."""
    return gym.vector.AsyncVectorEnv(env_fns, context="spawn")


@pytest.mark.parametrize("vector", [gym.vector.SyncVectorEnv, _spawned])
def test_vector_envs_of_four_run(vector):
    config = {**FAST, "observation": "points", "duration": 0.3}
    vec = vector([_make("flowmot/HighwayDrive-v0", config)] * 4)
    try:
        obs, info = vec.reset(seed=0)
        assert obs["points"].shape == (4, 28800, 4) and obs["count"].shape == (4, 1)
        assert info["ego_pose"].shape == (4, 4, 4)
        for _ in range(4):  # passes a truncation: vector autoreset, no ResetNeeded
            obs, reward, terminated, truncated, info = vec.step(np.array([1, 1, 3, 4]))
        assert reward.shape == (4,)
        labels = vec.call("labels")  # the variable-length data, one dict per env
        assert len(labels) == 4 and all(lab["lidar"]["points"].shape[1] == 4 for lab in labels)
        counts = [int(c[0]) for c in obs["count"]]
        assert counts == [len(lab["lidar"]["points"]) for lab in labels]
    finally:
        vec.close()


@pytest.mark.parametrize("action", [5, -1, 10**9, 1e9, 1.5, float("nan"), None, "1", True,
                                    np.array([0.5]), np.array([1, 2])])
def test_bad_actions_are_a_clear_error(action):
    env = gym.make("flowmot/HighwayDrive-v0", config=FAST)
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"action .*valid: 0 LANE_LEFT, 1 IDLE"):
        env.step(action)
    _, _, terminated, truncated, _ = env.step(np.int64(1))  # the env is still usable
    assert not truncated


def test_integer_like_actions_are_accepted_alike():
    results = []
    for action in (3, np.int64(3), np.array(3), np.array([3])):
        env = gym.make("flowmot/TwoWayDrive-v0", config=FAST)
        env.reset(seed=0)
        obs, reward, *_ = env.step(action)
        results.append((obs.tobytes(), reward))
    assert len(set(results)) == 1


def test_step_after_truncation_or_close_raises():
    env = gym.make("flowmot/HighwayDrive-v0", config={**FAST, "duration": 0.2})
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(1)  # before reset (unwrapped: our own check)
    env.reset(seed=0)
    env.step(1)
    *_, truncated, _ = env.step(1)
    assert truncated
    with pytest.raises(gym.error.ResetNeeded, match="call reset"):
        env.step(1)
    env.reset(seed=1)
    env.step(1)  # fine again after reset
    env.close()
    with pytest.raises(gym.error.ClosedEnvironmentError):
        env.unwrapped.step(1)
    with pytest.raises(gym.error.ClosedEnvironmentError):
        env.unwrapped.reset(seed=0)
    env.close()  # closing twice is harmless


def test_drive_action_moves_the_ego_and_reward_is_highway_envs():
    def run(action):
        env = gym.make("flowmot/HighwayDrive-v0",
                       config={**FAST, "parked_vehicles": False, "duration": 3.0})
        env.reset(seed=2)
        rewards = []
        for _ in range(15):
            _, reward, terminated, _, _ = env.step(action)
            rewards.append(reward)
            if terminated:
                break
        return env.unwrapped.traffic.vehicle.position.copy(), rewards

    (faster, r_fast), (slower, r_slow) = run(3), run(4)
    assert faster[0] - slower[0] > 5.0  # FASTER drives farther than SLOWER in 1.5 s
    assert np.mean(r_fast) > np.mean(r_slow)  # highway-env's speed term
    assert all(0.0 <= r <= 1.0 for r in r_fast + r_slow)  # its normalised reward


def test_drive_crash_terminates_the_autopilot_crash_does_not():
    for env_id, ends in (("flowmot/HighwayDrive-v0", True), ("flowmot/HighwayLidar-v0", False)):
        env = gym.make(env_id, config={**QUIET, "ego_controller": "action" if ends else "idm",
                                       "observation": "truth"})
        env.reset(seed=0)
        u = env.unwrapped
        road, ego = u.traffic.road, u.traffic.vehicle
        wall = Vehicle(road, ego.position + np.array([6.0, 0.0]), heading=0.0, speed=0.0)
        road.vehicles[:] = [ego, wall]
        u.world.adopt_vehicles(road.vehicles, ego)
        for _ in range(20):
            _, _, terminated, _, info = env.step(3)
            if info["crashed"]:
                break
        assert info["crashed"] and terminated is ends


def test_no_method_is_replaced_on_highway_env_instances():
    env = make_lidar_env("highway", FAST)
    env.reset(seed=0)
    traffic = env.traffic
    for name in ("_reward", "_info", "define_spaces"):
        assert name not in vars(traffic)  # overrides live in our subclass
    assert isinstance(traffic, HighwayEnv) and type(traffic).__module__ == "envs.traffic"
    assert "observe" not in vars(traffic.observation_type)
    for vehicle in traffic.road.vehicles:
        assert not any(k.startswith("flowmot") for k in vars(vehicle))
        assert env.world.track_id(vehicle) is not None


def test_scenarios_are_subclasses_with_default_config():
    from envs.scenarios import SCENARIOS, HighwayDriveEnv, HighwayLidarEnv

    assert HighwayLidarEnv.default_config()["traffic"]["vehicles_count"] == 30
    drive = HighwayDriveEnv.default_config()
    assert drive["ego_controller"] == "action" and drive["observation"] == "truth"
    assert drive["traffic"]["vehicles_count"] == 30  # the scenario's overrides stay
    assert SCENARIOS["roundabout"].lidar.default_config()["ego_lane_change"] is False
    assert SCENARIOS["highway"].drive is HighwayDriveEnv
    assert gym.spec("flowmot/HighwayDrive-v0").entry_point == "envs.scenarios:HighwayDriveEnv"


def test_lazy_scan_labels_do_not_depend_on_when_they_are_read():
    """truth mode casts scans on demand, each from its own frame seed."""
    def run(read_every_step):
        env = gym.make("flowmot/HighwayDrive-v0", config=FAST)
        env.reset(seed=5)
        seen = None
        for i in range(3):
            env.step(1)
            if read_every_step or i == 2:
                seen = env.unwrapped.labels()
        return seen

    a, b = run(True), run(False)
    np.testing.assert_array_equal(a["lidar"]["points"], b["lidar"]["points"])
    np.testing.assert_array_equal(a["flow"], b["flow"])
    np.testing.assert_array_equal(a["boxes"], b["boxes"])


def test_truth_mode_keeps_the_traffic_of_points_mode():
    worlds = []
    for mode in ("points", "truth"):
        env = gym.make("flowmot/HighwayLidar-v0", config={**FAST, "observation": mode})
        env.reset(seed=4)
        for _ in range(3):
            env.step(1)
        worlds.append(env.unwrapped.labels(flow=False)["boxes"])
    np.testing.assert_array_equal(*worlds)


# ------------------------------------------------------------------ conventions, every mode
def _quiet(mode: str):
    env = make_lidar_env("highway", {**QUIET, "observation": mode})
    env.reset(seed=0)
    return env


def test_truth_rows_left_lane_car_has_positive_y_and_faster_car_forward_velocity():
    env = _quiet("truth")
    speed = float(env.traffic.vehicle.speed)
    _place(env, lane_id=0, ahead=12.0, speed=speed + 4.0)  # lane 0 = left of the ego's lane 1
    obs, *_ = env.step(1)
    assert obs.shape == (9, 7)
    np.testing.assert_allclose(obs[0], [1, 0, 0, speed, 0, 1, 0], atol=1e-5)  # the ego row
    car = obs[1]
    assert car[0] == 1 and car[1] == pytest.approx(12.4, abs=1e-3)  # 12 m + 0.4 m closed up
    assert car[2] == pytest.approx(4.0, abs=1e-4)  # +y: to the left
    assert car[3] == pytest.approx(4.0, abs=1e-4) and car[4] == pytest.approx(0.0, abs=1e-6)
    assert car[5] == pytest.approx(1.0) and car[6] == pytest.approx(0.0, abs=1e-6)
    assert not obs[2:].any()  # absent rows are zeros


def test_points_mode_left_car_points_have_positive_y_and_forward_flow():
    env = _quiet("points")
    speed = float(env.traffic.vehicle.speed)
    car = _place(env, lane_id=0, ahead=12.0, speed=speed + 4.0)
    obs, *_ = env.step(1)
    env.step(1)
    labels = env.labels()
    # last scan's points of the car, and their flow into this scan
    prev_instance = env._prev.scan.instance
    mask = prev_instance == env.world.track_id(car)
    assert mask.sum() > 10
    assert (env._prev.scan.points[mask, 1] > 2.0).all()
    forward = labels["flow"][mask, 0]
    np.testing.assert_allclose(forward, 0.4, atol=1e-3)  # 4 m/s faster, 0.1 s


def test_bev_left_car_is_in_the_left_half_ahead():
    env = _quiet("bev")
    speed = float(env.traffic.vehicle.speed)
    _place(env, lane_id=0, ahead=12.0, speed=speed)
    image, *_ = env.step(1)
    assert image.shape == (3, 64, 64) and image.dtype == np.uint8
    rows, cols = np.nonzero(image[0])
    assert len(rows) > 0
    assert (cols < 32).all()  # left of the centre column (y > 0)
    assert (rows < 32).all()  # above the centre row (ahead)
    # the car's cells: 12.4 m ahead, 4 m left at 1.25 m cells
    assert abs(np.median(rows) - (32 - 12.4 / 1.25)) <= 2.5
    assert abs(np.median(cols) - (32 - 4.0 / 1.25)) <= 1.5
    assert image[1].max() > 0 and image[2].sum() > 0  # heights and ground seen


def test_bev_image_reference():
    points = np.array([[39.0, 39.0, -1.0, 0], [-39.9, -39.9, 0.27, 0], [0.1, 0.1, -1.73, 0]],
                      dtype=np.float32)
    ground = np.array([False, False, True])
    image = bev_image(points, ground, -1.73, 40.0, 4)  # 20 m cells
    assert image[0, 0, 0] == 64 and image[0, 3, 3] == 64 and image[0].sum() == 128
    assert image[1, 3, 3] == round(2.0 / 4.0 * 255)  # 2 m above the ground
    assert image[2, 1, 1] == 255 and image[2].sum() == 255  # centre-left-front cell


def test_object_rows_reference():
    boxes = np.array([[50.0, 0, 0, 4, 2, 1.5, 0], [3.0, -4, 0, 4, 2, 1.5, np.pi / 2],
                      [200.0, 0, 0, 4, 2, 1.5, 0]])
    velocities = np.array([[1.0, 0], [0, -2.0], [0, 0]])
    rows = object_rows(boxes, velocities, 20.0, 3, 100.0, normalize=False)
    np.testing.assert_allclose(rows[1], [1, 3, -4, 0, -2, 0, 1], atol=1e-6)  # nearest first
    np.testing.assert_allclose(rows[2], [1, 50, 0, 1, 0, 1, 0], atol=1e-6)
    assert not rows[3].any()  # the 200 m object is out of range
    scaled = object_rows(boxes, velocities, 20.0, 3, 100.0)
    np.testing.assert_allclose(scaled[2, :5], [1, 0.5, 0, 1 / 40, 0], atol=1e-6)
    assert scaled[0, 3] == pytest.approx(0.5)
    empty = object_rows(np.zeros((0, 7)), np.zeros((0, 2)), 10.0, 2, 100.0)
    assert empty.shape == (3, 7) and not empty[1:].any()  # nothing seen (a tracker at start)


@pytest.mark.parametrize("key, value", [("observation", "tracks"), ("observation", "rgb"),
                                        ("objects_count", 0), ("bev_cells", 2.5),
                                        ("objects_range", -1.0), ("cast_scan", "yes")])
def test_bad_observation_config_is_an_input_error(key, value):
    with pytest.raises(InputError, match=key):
        make_lidar_env("highway", {**FAST, key: value})
