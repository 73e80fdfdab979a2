"""Gymnasium environment: highway-env traffic seen by a ray-cast LiDAR.

One ``step()`` is one LiDAR scan: highway-env runs at a policy frequency
equal to the frame rate and a simulation frequency that is an integer
multiple of it (:func:`envs.config.simulation_frequency`). The scan is taken
at the instant after the step (no rolling shutter).

Observation: ``{"points": (P, 4) float32 padded with zeros, "count": ()
int64}``, P = the sensor's rays per revolution. Labels travel in ``info``
(docs/architecture.md, "The gymnasium env's info"):

- ``info["lidar"]``: ``points (N, 4) float32``, ``instance (N,) int32`` track id
  or -1, ``ground (N,) bool``, and per point its ``ring``, ``azimuth_index``
  and measured ``range``;
- ``info["boxes"] (M, 7)`` LiDAR frame, ``info["track_ids"] (M,)``,
  ``info["categories"]`` (KITTI names), ``info["velocities"] (M, 3)`` (world
  motion [m/s] in LiDAR axes), ``info["num_points"] (M,)``;
- ``info["ego_pose"] (4, 4)`` world-from-LiDAR (right-handed world);
- after a step, ``info["flow"] (N_prev, 3)``: scene flow of the previous
  scan's points into this scan's frame, from the actual poses, and
  ``info["flow_valid"]`` (False for points of vehicles that left the road).

Example:
    >>> import gymnasium as gym, envs
    >>> env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16"})
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> info["flow"].shape[0] == obs["count"]  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from highway_env import utils as hw_utils

import lidar_sim
from envs.config import (
    DEFAULT_NPC_CLASS,
    ENV_CLASSES,
    NPC_CLASSES,
    make_config,
    simulation_frequency,
)
from envs.roadside import CURB_HEIGHT, SIDEWALK_WIDTH
from envs.traffic import (
    hw_to_world_xy,
    hw_to_world_yaw,
    make_ego,
    scale_lane_speeds,
    scale_vehicle_speed,
)
from envs.world import EGO_TRACK_ID, TrafficWorld
from flowmot.boxes import transform_boxes
from flowmot.errors import InputError

SHAPE_FALLBACK = {"van": "car", "pedestrian": "box", "cyclist": "box"}


def _no_observation() -> None:
    """Stand-in for highway-env's observation, which we never use (it costs ~10 ms a step)."""
    return None


def _zero_reward(action: Any) -> float:
    return 0.0


def _empty_info(obs: Any, action: Any = None) -> dict:
    return {}


def _int_if_integral(value: float) -> float | int:
    return int(value) if float(value).is_integer() else float(value)


def lidar_spec_from_config(config: dict[str, Any]) -> lidar_sim.LidarSpec:
    """The lidar_sim preset named in ``config``.

    Raises:
        InputError: an unknown preset (the message lists the valid ones).
    """
    try:
        spec = lidar_sim.get_lidar_spec(config["lidar"])
    except lidar_sim.LidarSimError as error:
        raise InputError(str(error)) from None
    return spec


class LidarTrafficEnv(gym.Env):
    """highway-env scenario + roadside content + a ray-cast LiDAR (see module doc).

    Args:
        env: scenario name ("highway", "merge", "roundabout", "intersection", "two-way").
        config: overrides of :data:`envs.config.DEFAULT_CONFIG`.
        render_mode: None or "rgb_array" (bird's-eye view of the scan).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, env: str = "highway", config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode {render_mode!r}; valid: None, 'rgb_array'")
        self.render_mode = render_mode
        self.config = make_config(env, config)
        self.lidar = lidar_spec_from_config(self.config)
        if not self.config.get("lidar_noise", True):
            self.lidar = self.lidar.noiseless()
        frame_rate = float(self.config["frame_rate"])
        sim_hz, self.substeps = simulation_frequency(frame_rate,
                                                     float(self.config["min_simulation_frequency"]))
        self.metadata = {**self.metadata, "render_fps": frame_rate}
        self.dt = 1.0 / frame_rate
        self.max_steps = max(1, int(round(float(self.config["duration"]) * frame_rate)))
        traffic_config = {
            **self.config["traffic"],
            "simulation_frequency": _int_if_integral(sim_hz),  # intersection-v0 needs an int
            "policy_frequency": _int_if_integral(frame_rate),
            "duration": 1e9,  # truncation is ours (an integer step count)
            "other_vehicles_type": NPC_CLASSES.get(env, DEFAULT_NPC_CLASS),
            "offscreen_rendering": True,
        }
        traffic_cls = hw_utils.class_from_path(ENV_CLASSES[env].replace(":", "."))
        self.traffic = traffic_cls(config=traffic_config)
        if self.config["ego_controller"] != "action":
            # highway-env's rewards and info read attributes of its RL vehicle (speed_index,
            # target_speeds) that an autopilot ego lacks; with an autopilot, reward is 0.
            self.traffic._reward = _zero_reward
            self.traffic._info = _empty_info
        self.action_space = self.traffic.action_space
        n = self.lidar.n_rays
        reach = float(self.lidar.max_range) + 1.0
        low = np.array([-reach, -reach, -reach, 0.0], dtype=np.float32)
        high = np.array([reach, reach, reach, 1.0], dtype=np.float32)
        self.observation_space = spaces.Dict({
            "points": spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32),
            "count": spaces.Box(0, n, shape=(), dtype=np.int64),
        })
        self.world: TrafficWorld | None = None
        self._last: dict[str, Any] = {}
        self._last_info: dict[str, Any] = {}
        self._static_actors: tuple = ()
        self._structures: tuple = ()
        self._terrain = None

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cfg = self.config
        self.traffic.reset(seed=int(self.np_random.integers(0, 2**31 - 1)))
        self.traffic.observation_type.observe = _no_observation
        scale = float(cfg["speed_scale"])
        road = self.traffic.road
        scale_lane_speeds(road, scale)
        ego = make_ego(self.traffic, cfg["ego_controller"], bool(cfg["ego_lane_change"]))
        if cfg["ego_speed"] is None:
            scale_vehicle_speed(ego, scale)
        else:
            ego.speed = float(cfg["ego_speed"])
            if hasattr(ego, "target_speed"):
                ego.target_speed = float(cfg["ego_speed"])
        self.world = TrafficWorld(cfg, self.np_random, scale)
        self.world.adopt_vehicles(road.vehicles, ego, on_new=self._on_new_vehicle)
        self.world.decorate(road, ego)
        rough, swell = float(cfg["terrain_roughness"]), float(cfg["terrain_undulation"])
        self._terrain = (lidar_sim.Terrain(roughness_sd=rough, undulation_sd=swell,
                                           seed=int(self.np_random.integers(2**31)))
                         if rough > 0 or swell > 0 else None)  # world-anchored, seeded
        self._static_actors = tuple(
            lidar_sim.Actor(p.track_id, p.category, self._lift(p.box_world)[0],
                            self._shape(p.shape))
            for p in self.world.parked
        )
        self._structures = self._build_structures(road)
        self._steps = 0
        scene, pose, objects = self._snapshot()
        scan = self._cast(scene, pose)
        self._last = {"scene": scene, "pose": pose, "scan": scan, "flow": None}
        return self._observation(scan), self._info(scan, pose, objects)

    def step(self, action: Any):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        inner_action = None if self.config["ego_controller"] == "constant" else action
        _, reward, _, _, _ = self.traffic.step(inner_action)
        for agent in self.world.agents:
            agent.step(self.dt)
        self.world.adopt_vehicles(self.traffic.road.vehicles, self.traffic.vehicle,
                                  on_new=self._on_new_vehicle)
        self._steps += 1
        prev = self._last
        scene, pose, objects = self._snapshot()
        scan = self._cast(scene, pose)
        flow, valid = lidar_sim.scene_flow(prev["scan"], prev["scene"], scene, prev["pose"], pose,
                                           return_valid=True)
        self._last = {"scene": scene, "pose": pose, "scan": scan, "flow": flow,
                      "prev_scan": prev["scan"], "prev_pose": prev["pose"]}
        info = self._info(scan, pose, objects)
        info["flow"] = flow
        info["flow_valid"] = valid
        terminated = bool(self.traffic.vehicle.crashed)
        truncated = self._steps >= self.max_steps
        return self._observation(scan), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            gym.logger.warn("render() needs render_mode='rgb_array'")
            return None
        from envs.render import render_bev

        last = self._last
        if not last:
            raise RuntimeError("call reset() before render()")
        return render_bev(last["scan"], self._last_info, last.get("prev_scan"), last.get("flow"),
                          last.get("prev_pose"), self.lidar.max_range)

    def close(self) -> None:
        self.traffic.close()
        super().close()

    # ----------------------------------------------------------------- helpers
    def _on_new_vehicle(self, vehicle: Any) -> None:
        scale_vehicle_speed(vehicle, float(self.config["speed_scale"]))

    def _shape(self, shape: str) -> str:
        if shape in lidar_sim.SHAPES:
            return shape
        fallback = SHAPE_FALLBACK.get(shape, "box")
        return fallback if fallback in lidar_sim.SHAPES else "box"

    def _build_structures(self, road: Any) -> tuple:
        height = float(self.config["guard_rail_height"])
        rails: list[Any] = []
        for line in self.world.rail_polylines_world:
            rails.extend(lidar_sim.barrier_segments(line, height=height, first_id=len(rails)))
        for box in self.world.buildings_world:
            rails.append(lidar_sim.Actor(len(rails), "Building", box))
        clutter = self.world.clutter
        for line in clutter.sidewalk_polylines_world if clutter else ():
            rails.extend(lidar_sim.barrier_segments(
                line, height=CURB_HEIGHT, thickness=SIDEWALK_WIDTH, category="Sidewalk",
                max_length=8.0, first_id=len(rails)))  # short: they follow the terrain
        for item in clutter.items if clutter else ():
            rails.append(lidar_sim.Actor(len(rails), item.category, item.box_world, item.shape))
        for obj in getattr(road, "objects", []):  # e.g. the obstacle closing merge's ramp
            x, y = hw_to_world_xy(obj.position)
            size = (float(obj.LENGTH), float(obj.WIDTH), 1.0)
            box = np.array([x, y, size[2] / 2, *size, hw_to_world_yaw(obj.heading)])
            rails.append(lidar_sim.Actor(len(rails), "Barrier", box))
        lifted = self._lift(np.array([a.box for a in rails]))  # onto the terrain
        return tuple(lidar_sim.Actor(a.actor_id, a.category, box, a.shape)
                     for a, box in zip(rails, lifted, strict=True))

    def _lift(self, boxes_world: np.ndarray) -> np.ndarray:
        """Boxes standing on z = 0 moved onto the terrain (unchanged on flat ground)."""
        boxes = np.asarray(boxes_world, dtype=np.float64).reshape(-1, 7)
        return boxes if self._terrain is None else self._terrain.lift(boxes)

    def sensor_pose(self) -> np.ndarray:
        """World-from-LiDAR (4, 4) of the current instant."""
        ego_box = self.world.ego_box_world(self.traffic.vehicle)
        height = self.config["lidar_height"] or self.lidar.mount_height
        offset = float(self.config["lidar_offset_x"])
        x = ego_box[0] + offset * np.cos(ego_box[6])
        y = ego_box[1] + offset * np.sin(ego_box[6])
        ground = 0.0 if self._terrain is None else float(self._terrain.height([[x, y]])[0])
        pose = lidar_sim.sensor_pose(x, y, ego_box[6], float(height) + ground)
        pose[:3, :3] = pose[:3, :3] @ self.lidar.mount_rotation()  # mounting tilt
        return pose

    def _snapshot(self):
        ego = self.traffic.vehicle
        objects = self.world.objects(self.traffic.road.vehicles, ego)
        objects.boxes_world = self._lift(objects.boxes_world)  # labels and actors alike
        static_ids = {a.actor_id for a in self._static_actors}
        moving = [
            lidar_sim.Actor(int(tid), cat, box, self._shape(shape))
            for tid, cat, box, shape in zip(objects.track_ids, objects.categories,
                                            objects.boxes_world, objects.shapes, strict=True)
            if int(tid) not in static_ids
        ]
        ego_actor = lidar_sim.Actor(EGO_TRACK_ID, "Car",
                                    self._lift(self.world.ego_box_world(ego))[0], "car")
        scene = lidar_sim.Scene(actors=(ego_actor, *moving, *self._static_actors),
                                ground_z=0.0, structures=self._structures,
                                terrain=self._terrain)
        return scene, self.sensor_pose(), objects

    def _cast(self, scene: Any, pose: np.ndarray) -> Any:
        return lidar_sim.cast_scan(scene, self.lidar, pose, self.np_random,
                                   exclude_ids=(EGO_TRACK_ID,))

    def _observation(self, scan: Any) -> dict[str, np.ndarray]:
        points = np.zeros((self.lidar.n_rays, 4), dtype=np.float32)
        n = len(scan.points)
        points[:n] = scan.points
        return {"points": points, "count": np.asarray(n, dtype=np.int64)}

    def _info(self, scan: Any, pose: np.ndarray, objects: Any) -> dict[str, Any]:
        lidar_from_world = np.linalg.inv(pose)
        boxes = transform_boxes(objects.boxes_world, lidar_from_world)
        in_range = np.linalg.norm(boxes[:, :2], axis=1) <= float(self.config["max_range"])
        ids = objects.track_ids[in_range]
        velocities = objects.velocities_world[in_range] @ pose[:3, :3]
        counts = np.bincount(np.clip(scan.instance, -1, None) + 1,
                             minlength=int(objects.track_ids.max(initial=0)) + 2)
        num_points = counts[ids + 1] if len(ids) else np.zeros(0, dtype=np.int64)
        info = {
            "lidar": {"points": scan.points, "instance": scan.instance, "ground": scan.ground,
                      "ring": scan.ring, "azimuth_index": scan.azimuth_index,
                      "range": scan.range},
            "boxes": boxes[in_range],
            "track_ids": ids,
            "categories": [c for c, keep in zip(objects.categories, in_range, strict=True) if keep],
            "velocities": velocities,
            "num_points": num_points.astype(np.int64),
            "ego_pose": pose,
            "time": self._steps * self.dt,
            "frame": self._steps,
            "speed": float(self.traffic.vehicle.speed),
            "crashed": bool(self.traffic.vehicle.crashed),
        }
        self._last_info = info
        return info
