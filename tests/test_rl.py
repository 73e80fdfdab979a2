"""flowmot.rl: the tracks observation mode, the checkers on every registered id, and SB3
PPO on every observation mode (tiny budgets)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
import flowmot.rl as rl
from envs import make_lidar_env
from flowmot.errors import InputError
from tests.envs.test_rl_ready import QUIET as ENV_QUIET
from tests.envs.test_rl_ready import _place

FAST = {"lidar": "vlp16", "duration": 2.0}
QUIET = {**ENV_QUIET, "lidar": "hdl64e", "observation": "truth"}  # one car, no roadside


def test_tracks_ids_are_registered_idempotently():
    rl.register_tracks_envs()
    for env_id in rl.TRACKS_IDS:
        assert gym.spec(env_id).entry_point == "flowmot.rl:make_tracks_env"
    every = {k for k in gym.registry if k.startswith("flowmot/")}
    assert every == {*envs.ENV_IDS, *envs.DRIVE_IDS, *rl.TRACKS_IDS}


@pytest.mark.parametrize("env_id", sorted(rl.TRACKS_IDS))
def test_checkers_pass_on_every_tracks_id(env_id):
    env = gym.make(env_id, config=FAST)
    gym_check_env(_inner(env), skip_render_check=True)
    sb3_check_env(_inner(env), warn=True)


def _inner(env):
    """The TracksObservation under gym.make's wrappers."""
    while not isinstance(env, rl.TracksObservation):
        env = env.env
    return env


@pytest.mark.parametrize("tracker, flow", [("ab3dmot", "truth"), ("flowmot", "oracle"),
                                           ("flowmot", "nn")])
def test_tracker_and_flow_are_selectable(tracker, flow):
    env = gym.make("flowmot/TwoWayDriveTracks-v0", config=FAST, tracker=tracker, flow=flow)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(1)
    assert env.observation_space.contains(obs)
    inner = _inner(env)
    assert inner.tracker_name == tracker and inner.flow_name == flow


@pytest.mark.parametrize("kwargs, message", [({"tracker": "sort"}, "tracker"),
                                             ({"flow": "magic"}, "flow"),
                                             ({"detector": "yolo"}, "detector")])
def test_bad_tracks_options_are_input_errors(kwargs, message):
    with pytest.raises(InputError, match=message):
        gym.make("flowmot/HighwayDriveTracks-v0", config=FAST, **kwargs)


def test_tracks_wrap_only_truth_envs():
    with pytest.raises(InputError, match="truth"):
        rl.TracksObservation(make_lidar_env("highway", FAST))


def test_near_boxes_against_brute_force():
    rng = np.random.default_rng(0)
    points = rng.uniform(-30, 30, size=(4000, 3))
    boxes = np.array([[5.0, 5, 0, 4, 2, 1.5, 0.3], [-10.0, 2, 0, 8, 2.5, 3, 0],
                      [-8.0, 3, 9, 4, 2, 1.5, 2.0], [29.5, -29.5, 0, 4, 2, 1.5, 0]])
    # (the third overlaps the second, z plays no part; the fourth sits on the grid's edge)
    distance = np.linalg.norm(points[:, None, :2] - boxes[None, :, :2], axis=2)
    radius = np.hypot(boxes[:, 3], boxes[:, 4]) / 2 + 1.0
    inside = (distance <= radius).any(axis=1)
    for cell in (0.5, 1.0):
        mask = rl.near_boxes(points, boxes, margin=1.0, cell=cell)
        assert mask[inside].all() and inside.sum() > 100  # conservative: nothing lost
        outside = (distance > radius + 2 * cell * np.sqrt(2)).all(axis=1)
        assert not mask[outside].any()  # and at most ~two cells more
    assert not rl.near_boxes(points, np.zeros((0, 7)), 1.0).any()


def test_near_boxes_cell_lookup_matches_the_column_formulation():
    """The compiled cell lookup answers as numpy's floor/cast/compare columns do, NaN and
    points far off the grid included."""
    rng = np.random.default_rng(3)
    for dtype in (np.float32, np.float64):
        points = rng.uniform(-60, 60, size=(5000, 3)).astype(dtype)
        points[::97, 0] = np.nan
        points[::89, 1] = 1e30
        boxes = np.column_stack([rng.uniform(-50, 50, (9, 3)), rng.uniform(0.5, 8, (9, 3)),
                                 rng.uniform(-3, 3, 9)])
        for cell in (0.5, 1.0, 1.7):
            radius = np.hypot(boxes[:, 3], boxes[:, 4]) / 2 + 1.5 + cell
            origin = (boxes[:, :2] - radius[:, None]).min(axis=0) - cell
            shape = np.floor(((boxes[:, :2] + radius[:, None]).max(axis=0) - origin) / cell
                             ).astype(np.int64) + 2
            grid = rng.random((int(shape[0]), int(shape[1]))) < 0.5
            with np.errstate(invalid="ignore"):
                ix = np.floor((points[:, 0] - origin[0]) / cell).astype(np.intp)
                iy = np.floor((points[:, 1] - origin[1]) / cell).astype(np.intp)
            on_grid = (ix.view(np.uintp) < shape[0]) & (iy.view(np.uintp) < shape[1])
            want = np.zeros(len(points), bool)
            want[on_grid] = grid[ix[on_grid], iy[on_grid]]
            got = np.zeros(len(points), bool)
            rl._look_up_cells(points, float(origin[0]), float(origin[1]), float(cell), grid,
                              got)
            np.testing.assert_array_equal(got, want)
            assert want.any() and not want.all()


@pytest.mark.parametrize("tracker, flow", [("flowmot", "truth"), ("flowmot", "oracle"),
                                           ("ab3dmot", "truth")])
def test_tracks_rows_follow_the_conventions_and_match_truth(tracker, flow):
    """A car in the lane to the left, 4 m/s faster: y > 0, forward relative velocity."""
    env = rl.TracksObservation(make_lidar_env("highway", QUIET), tracker=tracker, flow=flow,
                               detector="perfect")
    env.reset(seed=0)
    base = env.unwrapped
    _place(base, lane_id=0, ahead=15.0, speed=float(base.traffic.vehicle.speed) + 4.0)
    for _ in range(6):
        obs, *_ = env.step(1)
    truth = base._observation()
    assert obs[1, 0] == 1 and not obs[2:, 0].any()  # one tracklet
    assert obs[1, 2] == pytest.approx(4.0, abs=0.3)  # left: y > 0
    assert obs[1, 1] == pytest.approx(truth[1, 1], abs=0.3)
    assert obs[1, 3] == pytest.approx(4.0, abs=1.0)  # forward relative velocity, from motion
    assert abs(obs[1, 4]) < 1.0 and obs[1, 5] == pytest.approx(1.0, abs=0.05)


def test_box_oracle_flow_tracks_as_the_exact_flow_does():
    """The registry's per-pair box oracle and the env's exact scene flow move FlowMOT's
    tracklets alike (both are exact for rigid vehicles), on the same seeded episode."""
    def rows(flow):
        env = gym.make("flowmot/HighwayDriveTracks-v0", config={"duration": 2.0}, flow=flow,
                       detector="perfect")
        out = [env.reset(seed=5)[0]] + [env.step(1)[0] for _ in range(8)]
        return np.stack(out)

    exact, oracle = rows("truth"), rows("oracle")
    np.testing.assert_array_equal(exact[..., 0], oracle[..., 0])  # the same tracklets
    assert exact[-1, 1:, 0].sum() >= 3
    np.testing.assert_allclose(exact, oracle, atol=0.02)  # 2 m, 0.8 m/s after scaling


def test_tracks_episode_is_reproducible_and_differs_from_truth():
    def run(seed):
        env = gym.make("flowmot/HighwayDriveTracks-v0", config=FAST)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(4):
            out.append(env.step(1)[0])
        return np.stack(out)

    np.testing.assert_array_equal(run(3), run(3))
    truth_env = gym.make("flowmot/HighwayDrive-v0", config=FAST)
    truth = [truth_env.reset(seed=3)[0]] + [truth_env.step(1)[0] for _ in range(4)]
    assert not np.array_equal(run(3), np.stack(truth))  # perception errors show


def _ppo(env_id: str, config: dict, policy: str) -> None:
    env = gym.make(env_id, config={**FAST, **config})
    model = PPO(policy, env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]} if policy != "CnnPolicy" else None)
    model.learn(total_timesteps=128)
    assert model.num_timesteps >= 128
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(int(action))


@pytest.mark.parametrize("env_id", ["flowmot/HighwayDrive-v0", "flowmot/HighwayDriveTracks-v0"])
def test_sb3_ppo_runs_on_truth_and_tracks(env_id):
    _ppo(env_id, {}, "MlpPolicy")


@pytest.mark.slow  # ~40 s each on the shared 2-core machine
@pytest.mark.parametrize("config, policy", [({"observation": "points"}, "MultiInputPolicy"),
                                            ({"observation": "bev"}, "CnnPolicy")])
def test_sb3_ppo_runs_on_points_and_bev(config, policy):
    _ppo("flowmot/HighwayDrive-v0", config, policy)


def test_tracks_ids_default_to_level_ground_and_keep_it_selectable():
    env = gym.make("flowmot/HighwayDriveTracks-v0", config=FAST)
    cfg = env.unwrapped.config
    assert cfg["terrain_roughness"] == cfg["terrain_undulation"] == cfg["terrain_verge"] == 0.0
    assert cfg["lidar"] == "vlp16" and cfg["observation"] == "truth"  # the user's keys win
    rough = gym.make("flowmot/HighwayDriveTracks-v0",
                     config={**FAST, "terrain_roughness": 0.03, "terrain_undulation": 0.08})
    assert rough.unwrapped.config["terrain_roughness"] == 0.03
    rough.reset(seed=0)
    assert rough.unwrapped._terrain is not None and rough.unwrapped._terrain.rough
    assert gym.make("flowmot/HighwayDrive-v0").unwrapped.config["terrain_roughness"] > 0


def test_tracks_velocities_are_the_truth_rows_quantity_on_a_curved_road():
    """On the roundabout (the sensor turns), each tracklet's velocity is the truth row's:
    the object's world velocity minus the ego's, in the current LiDAR axes. Differencing
    LiDAR-frame centres would add the sensor's turn (metres a second here)."""
    from envs.observation import SPEED_NORM

    env = rl.make_tracks_env("roundabout", {"lidar": "vlp16", "duration": 10.0},
                             detector="perfect")
    base = env.unwrapped
    scale = base.config["objects_range"]
    _, info = env.reset(seed=0)
    yaw0 = np.arctan2(info["ego_pose"][1, 0], info["ego_pose"][0, 0])
    diffs = []
    for k in range(12):
        obs, _, _, _, info = env.step(1)
        truth = base._observation()
        for row in obs[1:][obs[1:, 0] > 0] if k >= 4 else ():
            distance = np.linalg.norm(truth[1:, 1:3] - row[1:3], axis=1) * scale
            j = int(np.argmin(distance))
            if truth[1 + j, 0] and distance[j] < 1.0:
                diffs.append(np.linalg.norm(row[3:5] - truth[1 + j, 3:5]) * SPEED_NORM)
    turned = np.arctan2(info["ego_pose"][1, 0], info["ego_pose"][0, 0]) - yaw0
    assert abs(np.degrees(turned)) > 5  # a curved road: the sensor turned
    assert len(diffs) >= 10
    assert np.median(diffs) < 0.3  # m/s
