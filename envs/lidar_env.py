"""Gymnasium environment: highway-env traffic seen by a ray-cast LiDAR.

One ``step()`` is one LiDAR scan: highway-env runs at a policy frequency
equal to the frame rate and a simulation frequency that is an integer
multiple of it (:func:`envs.config.simulation_frequency`). The scan is taken
at the instant after the step (no rolling shutter).

The observation is chosen by the config key ``observation``
(:mod:`envs.observation`: ``points``, ``bev``, ``truth``). ``info`` holds only
what vector envs can stack: ``ego_pose (4, 4)`` world-from-LiDAR, ``time``,
``frame``, ``speed``, ``crashed``. The variable-length per-step data (the scan
with per-point labels, boxes, track ids, flow) comes from the accessor
:meth:`LidarTrafficEnv.labels` (``env.unwrapped.labels()``;
``vector_env.call("labels")``; docs/rl.md):

- ``lidar``: ``points (N, 4) float32``, ``instance (N,) int32`` track id
  or -1, ``ground (N,) bool``, and per point its ``ring``, ``azimuth_index``
  and measured ``range``;
- ``boxes (M, 7)`` LiDAR frame, ``track_ids (M,)``, ``categories`` (KITTI
  names), ``velocities (M, 3)`` (world motion [m/s] in LiDAR axes),
  ``num_points (M,)``;
- ``ego_pose``, ``time``, ``frame``, ``speed``, ``crashed`` as in ``info``;
- after a step, ``flow (N_prev, 3)``: scene flow of the previous scan's points
  into this scan's frame, from the actual poses, and ``flow_valid`` (False for
  points of vehicles that left the road).

Example:
    >>> import gymnasium as gym, envs
    >>> env = gym.make("flowmot/HighwayLidar-v0", config={"lidar": "vlp16"})
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(1)
    >>> labels = env.unwrapped.labels()  # doctest: +SKIP
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import lidar_sim
from envs import observation as obs_modes
from envs.config import VEHICLE_TYPES, merge_config, simulation_frequency, validate_config
from envs.roadside import (
    CURB_HEIGHT,
    SIDEWALK_WIDTH,
    VERGE_RAMP,
    kerb_offset,
    road_crown,
    road_segments,
)
from envs.traffic import (
    hw_to_world_xy,
    hw_to_world_yaw,
    make_ego,
    scale_lane_speeds,
    scale_vehicle_speed,
    traffic_class,
)
from envs.world import EGO_TRACK_ID, ObjectTable, TrafficWorld
from flowmot.boxes import transform_boxes
from flowmot.errors import InputError

SHAPE_FALLBACK = {"van": "car", "pedestrian": "box", "cyclist": "box"}
PER_POINT_FIELDS = ("points", "instance", "ground", "ring", "azimuth_index", "range",
                    "time_offset", "deskewed")
DEFAULT_NPC_CLASS = "envs.traffic.TrafficIDMVehicle"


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


@dataclass
class _Frame:
    """One instant: the scene and the sensor pose, the scan once cast, derived labels."""

    index: int
    scene: Any
    pose: np.ndarray
    objects: ObjectTable
    speed: float
    crashed: bool
    scan: Any = None
    in_range: dict[str, Any] | None = None
    labels: dict[str, Any] | None = None
    flow: tuple[np.ndarray, np.ndarray] | None = None


class LidarTrafficEnv(gym.Env):
    """highway-env scenario + roadside content + a ray-cast LiDAR (see module doc).

    Abstract: a scenario subclass (:mod:`envs.scenarios`) names the highway-env
    environment (``traffic_path``) and overrides :meth:`default_config`.

    Args:
        config: overrides of the scenario's :meth:`default_config`.
        render_mode: None or "rgb_array" (bird's-eye view of the scan).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    scenario: ClassVar[str] = ""
    traffic_path: ClassVar[str] = ""
    npc_class: ClassVar[str] = DEFAULT_NPC_CLASS
    world_class: ClassVar[type[TrafficWorld]] = TrafficWorld

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The base configuration, every key with its unit; a scenario class overrides
        some keys (``merge_config(super().default_config(), {...})``)."""
        return {
            "lidar": "hdl64e",  # lidar_sim preset name
            "lidar_noise": True,  # range noise/dropout of the preset; False: exact geometry
            "lidar_height": None,  # [m] sensor above the ground; None: the preset's (1.73, KITTI)
            "lidar_offset_x": 0.0,  # [m] sensor ahead of the ego box centre
            "frame_rate": 10.0,  # [Hz] scans per second = policy frequency; one step() = one scan
            "min_simulation_frequency": 10.0,  # [Hz] the simulation runs at
            # frame_rate * ceil(this / frame_rate)
            "duration": 10.0,  # [s] episode length (truncation)
            "speed_scale": 1.0,  # [] multiplies traffic target speeds and lane speed limits
            "ego_speed": None,  # [m/s] ego target speed (the IDM ego keeps to lane speed limits,
            # which speed_scale scales); None: the scenario's default * speed_scale
            "ego_controller": "idm",  # "idm" (autopilot, never crashes in practice) | "action"
            # (the action drives the ego) | "constant" (keeps its speed and lane)
            "ego_lane_change": True,  # the IDM ego may change lanes (MOBIL)
            "vehicle_types": copy.deepcopy(VEHICLE_TYPES),  # category -> p, lwh [m], spread, shape
            "parked_vehicles": True,  # parked cars along the road edges (static, labelled)
            "parked_density": 0.35,  # [] fraction of 7 m roadside slots holding a parked car
            "parked_gap": 0.6,  # [m] from the road edge to the parked car's side
            "guard_rails": True,  # barriers along the road edges, outside the parked cars
            # (unlabelled)
            "guard_rail_offset": 5.0,  # [m] from the road edge to the rail
            "guard_rail_height": 0.8,  # [m]
            "buildings": True,  # box buildings set back from the road edges (unlabelled)
            "building_setback": 10.0,  # [m] from the road edge to the facade
            "building_density": 0.6,  # [] fraction of 18 m frontage slots holding a building
            "building_frontage_min": 8.0,  # [m] a building's frontage along the road, drawn
            "building_frontage_max": 16.0,  # uniform in [min, max] (the slot is 18 m)
            "roadside_clutter": True,  # raised sidewalks, poles, signs, trees, hedges (unlabelled)
            "garden_walls": 0.0,  # [] fraction of 5 m slots behind the sidewalk with a garden
            # wall 0.8-1.6 m high (with roadside_clutter; the city's: envs.world.STATIC_WORLD)
            "terrain_roughness": 0.02,  # [m] sd of the ground's bumps (lidar_sim.Terrain); 0: none
            "terrain_undulation": 0.12,  # [m] sd of the ground's long swell (~10 m); 0: none
            "terrain_verge": 0.2,  # [m] sd of the verges' height beyond the sidewalks (lawns,
            # banks, lots; with roadside_clutter); 0: none
            "terrain_camber": 0.0,  # [m/m] fall each side of a straight two-way road's crown
            "pedestrians": 6,  # [] scripted pedestrians walking along the roadside
            "crossing_pedestrians": 0,  # [] scripted pedestrians crossing the road ahead of the ego
            "cyclists": 3,  # [] scripted cyclists riding on the road shoulder
            "vru_range": 120.0,  # [m] pedestrians/cyclists are placed within this distance
            "max_range": 120.0,  # [m] objects farther than this from the sensor are not labelled
            "traffic": {},  # passed to the highway-env environment (shallow update)
            # --- what step() returns (docs/rl.md)
            "observation": "points",  # "points" | "bev" | "truth" (envs.observation);
            # "tracks": flowmot.rl
            "cast_scan": None,  # cast the LiDAR every step; None: when the observation needs it
            # (points, bev); otherwise the scan is cast on demand by labels() and render()
            "objects_count": 8,  # [] K nearest objects in the truth/tracks rows (plus the ego row)
            "objects_range": 100.0,  # [m] objects farther than this are absent from the rows
            "objects_normalize": True,  # rows scaled to [-1, 1] (x, y / objects_range;
            # v / 40 m/s)
            "bev_range": 40.0,  # [m] half extent of the bev image around the ego
            "bev_cells": 64,  # [] bev image width and height in cells
        }

    @classmethod
    def make_config(cls, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """:meth:`default_config` with ``overrides`` (``traffic`` merged one level deep),
        checked.

        Raises:
            InputError: an unknown key or an unusable value.
        """
        config = merge_config(cls.default_config(), overrides)
        config["env"] = cls.scenario
        validate_config(config, traffic_class(cls.traffic_path).default_config())
        return config

    def __init__(self, config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        if not self.scenario:
            raise TypeError("LidarTrafficEnv is abstract: use a scenario class of envs.scenarios")
        if render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode {render_mode!r}; valid: None, 'rgb_array'")
        self.render_mode = render_mode
        self.config = self.make_config(config)
        cfg = self.config
        self.lidar = lidar_spec_from_config(cfg)
        if not cfg.get("lidar_noise", True):
            self.lidar = self.lidar.noiseless()
        frame_rate = float(cfg["frame_rate"])
        sim_hz, self.substeps = simulation_frequency(frame_rate,
                                                     float(cfg["min_simulation_frequency"]))
        self.metadata = {**self.metadata, "render_fps": frame_rate}
        self.dt = 1.0 / frame_rate
        self.max_steps = max(1, int(round(float(cfg["duration"]) * frame_rate)))
        traffic_config = {
            **cfg["traffic"],
            "simulation_frequency": _int_if_integral(sim_hz),  # intersection-v0 needs an int
            "policy_frequency": _int_if_integral(frame_rate),
            "duration": 1e9,  # truncation is ours (an integer step count)
            "other_vehicles_type": self.npc_class,
            "offscreen_rendering": True,
        }
        self.traffic = traffic_class(self.traffic_path)(config=traffic_config)
        # highway-env's reward and info read attributes of its RL vehicle (speed_index,
        # target_speeds) that an autopilot ego lacks; with an autopilot, reward is 0.
        self.traffic.rl_ego = cfg["ego_controller"] == "action"
        self.action_space = self.traffic.action_space
        self.mode = cfg["observation"]
        self.eager_scan = (self.mode in ("points", "bev") if cfg["cast_scan"] is None
                           else bool(cfg["cast_scan"]))
        reach = float(self.lidar.max_range) + 1.0
        if self.mode == "points":
            self.observation_space = obs_modes.points_space(self.lidar.n_rays, reach)
        elif self.mode == "bev":
            self.observation_space = obs_modes.bev_space(int(cfg["bev_cells"]))
        else:
            self.observation_space = obs_modes.objects_space(
                int(cfg["objects_count"]), bool(cfg["objects_normalize"]),
                float(cfg["objects_range"]))
        self.world: TrafficWorld | None = None
        self._frame: _Frame | None = None
        self._prev: _Frame | None = None
        self._static_actors: tuple = ()
        self._structures: tuple = ()
        self._scan_seed = 0
        self._needs_reset = True
        self._closed = False
        self._terrain = None

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``reset(seed=s)`` is bit-for-bit reproducible."""
        if self._closed:
            raise gym.error.ClosedEnvironmentError("reset() after close()")
        super().reset(seed=seed)
        cfg = self.config
        self.traffic.reset(seed=int(self.np_random.integers(0, 2**31 - 1)))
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
        self.world = self.world_class(cfg, self.np_random, scale)
        self.world.adopt_vehicles(road.vehicles, ego, on_new=self._on_new_vehicle)
        self.world.decorate(road, ego)
        rough, swell = float(cfg["terrain_roughness"]), float(cfg["terrain_undulation"])
        crown = road_crown(road.network.lanes_list()) if cfg["terrain_camber"] > 0 else None
        camber = {} if crown is None else {"camber": float(cfg["terrain_camber"]),
                                           "crown_y": crown[0], "camber_width": crown[1]}
        verge = self._verge(road) if cfg["roadside_clutter"] else {}
        self._terrain = (lidar_sim.Terrain(roughness_sd=rough, undulation_sd=swell,
                                           seed=int(self.np_random.integers(2**31)),
                                           **camber, **verge)
                         if rough > 0 or swell > 0 or camber or verge else None)  # world-anchored
        self._static_actors = tuple(
            lidar_sim.Actor(p.track_id, p.category, self._lift(p.box_world)[0],
                            self._shape(p.shape))
            for p in self.world.parked
        )
        self._structures = self._build_structures(road)
        if not self.eager_scan:  # scans cast on demand draw their noise from per-frame seeds
            self._scan_seed = int(self.np_random.integers(0, 2**63 - 1))
        self._steps = 0
        self._prev = None
        self._frame = self._snapshot()
        self._needs_reset = False
        return self._observation(), self._step_info()

    def step(self, action: Any):
        """Advance one scan; ``action`` is checked against ``action_space`` first.

        Raises:
            InputError: an action of the wrong type, NaN or out of range.
            gymnasium.error.ResetNeeded: before ``reset()``, or after the episode ended.
            gymnasium.error.ClosedEnvironmentError: after ``close()``.
        """
        if self._closed:
            raise gym.error.ClosedEnvironmentError("step() after close()")
        if self._needs_reset:
            raise gym.error.ResetNeeded(
                "step() before reset() or after the episode ended (terminated or truncated): "
                "call reset()")
        action = self.check_action(action)
        inner_action = None if self.config["ego_controller"] == "constant" else action
        _, reward, hw_terminated, _, _ = self.traffic.step(inner_action)
        for agent in self.world.agents:
            agent.step(self.dt)
        self.world.adopt_vehicles(self.traffic.road.vehicles, self.traffic.vehicle,
                                  on_new=self._on_new_vehicle)
        self._steps += 1
        self._prev = self._frame
        self._prev.in_range = self._prev.labels = None  # only the scan is needed from now on
        self._frame = self._snapshot()
        # an autopilot ego's crash is reported in info only (simulate redraws such episodes)
        terminated = self.traffic.rl_ego and (bool(hw_terminated) or self._frame.crashed)
        truncated = self._steps >= self.max_steps
        self._needs_reset = terminated or truncated
        return self._observation(), float(reward), terminated, truncated, self._step_info()

    def check_action(self, action: Any) -> Any:
        """``action`` as highway-env takes it, after checking it against ``action_space``.

        Raises:
            InputError: wrong type (a float, None, a string), NaN, or out of range;
                the message lists the valid actions.
        """
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            names = getattr(self.traffic.action_type, "actions", None) or {}
            valid = ", ".join(f"{k} {names[k]}" if k in names else str(k)
                              for k in range(int(space.start), int(space.start + space.n)))
            value = action
            if isinstance(value, np.ndarray) and value.size == 1 \
                    and np.issubdtype(value.dtype, np.integer):
                value = value.reshape(-1)[0]
            if isinstance(value, np.integer):
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputError(f"action {action!r}: expected an integer action; valid: {valid}")
            if not space.contains(value):
                raise InputError(f"action {value} out of range; valid: {valid}")
            return value
        try:
            value = np.asarray(action, dtype=space.dtype)
        except (TypeError, ValueError):
            raise InputError(f"action {action!r}: expected an array of shape {space.shape}") \
                from None
        if value.shape != space.shape or not np.isfinite(value).all() \
                or not space.contains(value):
            raise InputError(f"action {action!r}: expected finite values of shape "
                             f"{space.shape} in [{space.low.min()}, {space.high.max()}]")
        return value

    def labels(self, flow: bool = True) -> dict[str, Any]:
        """The current scan and its labels (keys in the module doc), cast if not cast yet.

        Args:
            flow: include ``flow`` and ``flow_valid`` after a step (computed on first use).

        Raises:
            gymnasium.error.ResetNeeded: before ``reset()``.
        """
        frame = self._require_frame()
        if frame.labels is None:
            scan = self._scan(frame)
            objects = self._in_range(frame)
            counts = np.bincount(np.clip(scan.instance, -1, None) + 1,
                                 minlength=int(frame.objects.track_ids.max(initial=0)) + 2)
            ids = objects["track_ids"]
            num_points = counts[ids + 1] if len(ids) else np.zeros(0, dtype=np.int64)
            frame.labels = {
                "lidar": {"points": scan.points, "instance": scan.instance,
                          "ground": scan.ground, "ring": scan.ring,
                          "azimuth_index": scan.azimuth_index, "range": scan.range},
                **objects,
                "num_points": num_points.astype(np.int64),
                **self._step_info(),
            }
        out = dict(frame.labels)
        if flow and self._prev is not None:
            out["flow"], out["flow_valid"] = self.scene_flow()
        return out

    def scene_flow(self, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Flow ``(N_prev, 3)`` of the previous scan's points into this frame and its
        validity mask, from the actual poses (``lidar_sim.scene_flow``; computed once).

        Args:
            mask: ``(N_prev,)`` bool: the flow of these points only (not cached; the
                cost scales with their number).

        Raises:
            gymnasium.error.ResetNeeded: before the first step of an episode.
        """
        frame = self._require_frame()
        if self._prev is None:
            raise gym.error.ResetNeeded("no scene flow before the first step of an episode")
        prev = self._prev
        if mask is not None:
            scan = self._scan(prev)
            rows = np.flatnonzero(mask)  # one gather per field: ~10x cheaper than the mask
            subset = dataclasses.replace(scan, **{
                name: np.take(getattr(scan, name), rows, axis=0) for name in PER_POINT_FIELDS
                if getattr(scan, name) is not None})
            return lidar_sim.scene_flow(subset, prev.scene, frame.scene, prev.pose, frame.pose,
                                        return_valid=True)
        if frame.flow is None:
            frame.flow = lidar_sim.scene_flow(self._scan(prev), prev.scene, frame.scene,
                                              prev.pose, frame.pose, return_valid=True)
        return frame.flow

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            gym.logger.warn("render() needs render_mode='rgb_array'")
            return None
        from envs.render import render_bev

        frame = self._require_frame()
        labels = self.labels()
        prev = self._prev
        return render_bev(self._scan(frame), labels, None if prev is None else self._scan(prev),
                          labels.get("flow"), None if prev is None else prev.pose,
                          self.lidar.max_range)

    def close(self) -> None:
        if not self._closed:
            self.traffic.close()
            self._closed = True
            self._frame = self._prev = None
        super().close()

    # ----------------------------------------------------------------- helpers
    def _require_frame(self) -> _Frame:
        if self._closed:
            raise gym.error.ClosedEnvironmentError("the env is closed")
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() first")
        return self._frame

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

    def _verge(self, road: Any) -> dict[str, Any]:
        """Terrain arguments of the verges beyond the sidewalks (none when ``terrain_verge``
        is 0): the lane strips within the lattice's half period of the ego's start."""
        sd = float(self.config["terrain_verge"])
        if sd <= 0:
            return {}
        back = kerb_offset(self.config["parked_gap"]) + SIDEWALK_WIDTH  # sidewalk's back edge
        centre_hw = np.asarray(self.traffic.vehicle.position, dtype=np.float64)
        reach = lidar_sim.terrain.TEXTURE / 2 + 20.0  # [m] the lattice's cell is 1 m
        return {"verge_sd": sd, "verge_from": back, "verge_ramp": VERGE_RAMP,
                "road": road_segments(road.network.lanes_list(), centre_hw, reach)}

    def _lift(self, boxes_world: np.ndarray) -> np.ndarray:
        """Boxes standing on z = 0 moved onto the terrain (unchanged on flat ground)."""
        boxes = np.asarray(boxes_world, dtype=np.float64).reshape(-1, 7)
        return boxes if self._terrain is None else self._terrain.lift(boxes)

    @property
    def lidar_height(self) -> float:
        """The sensor's height above the ground under it [m]: ``config["lidar_height"]``,
        else the preset's mount height."""
        height = self.config["lidar_height"]
        return float(self.lidar.mount_height if height is None else height)

    @property
    def ground_z_lidar(self) -> float:
        """The height of the level ground in the LiDAR frame [m] (minus the sensor height):
        where simulated false positives stand and the BEV image's ground level."""
        return -self.lidar_height

    def sensor_pose(self) -> np.ndarray:
        """World-from-LiDAR (4, 4) of the current instant."""
        ego_box = self.world.ego_box_world(self.traffic.vehicle)
        height = self.lidar_height
        offset = float(self.config["lidar_offset_x"])
        x = ego_box[0] + offset * np.cos(ego_box[6])
        y = ego_box[1] + offset * np.sin(ego_box[6])
        ground = 0.0 if self._terrain is None else float(self._terrain.height([[x, y]])[0])
        pose = lidar_sim.sensor_pose(x, y, ego_box[6], float(height) + ground)
        pose[:3, :3] = pose[:3, :3] @ self.lidar.mount_rotation()  # mounting tilt
        return pose

    def _snapshot(self) -> _Frame:
        """The current instant; with an eager scan it is cast now (the seeded stream)."""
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
        frame = _Frame(self._steps, scene, self.sensor_pose(), objects, float(ego.speed),
                       bool(ego.crashed))
        if self.eager_scan:
            frame.scan = self._cast(frame, self.np_random)
        return frame

    def _scan(self, frame: _Frame) -> Any:
        """The frame's scan, cast on first use with the frame's own noise seed."""
        if frame.scan is None:
            frame.scan = self._cast(frame, np.random.default_rng([self._scan_seed, frame.index]))
        return frame.scan

    def _cast(self, frame: _Frame, rng: np.random.Generator) -> Any:
        return lidar_sim.cast_scan(frame.scene, self.lidar, frame.pose, rng,
                                   exclude_ids=(EGO_TRACK_ID,))

    def _in_range(self, frame: _Frame) -> dict[str, Any]:
        """Objects within ``max_range``: LiDAR-frame boxes, ids, categories, velocities."""
        if frame.in_range is None:
            objects, pose = frame.objects, frame.pose
            boxes = transform_boxes(objects.boxes_world, np.linalg.inv(pose))
            keep = np.linalg.norm(boxes[:, :2], axis=1) <= float(self.config["max_range"])
            frame.in_range = {
                "boxes": boxes[keep],
                "track_ids": objects.track_ids[keep],
                "categories": [c for c, k in zip(objects.categories, keep, strict=True) if k],
                "velocities": objects.velocities_world[keep] @ pose[:3, :3],
            }
        return frame.in_range

    def ego_velocity_lidar(self) -> np.ndarray:
        """The ego's world motion [m/s] in the current LiDAR axes, ``(3,)``."""
        frame = self._require_frame()
        vx, vy = hw_to_world_xy(self.traffic.vehicle.velocity)
        return np.array([vx, vy, 0.0]) @ frame.pose[:3, :3]

    def _observation(self) -> Any:
        frame = self._frame
        cfg = self.config
        if self.mode == "points":
            return obs_modes.padded_points(frame.scan.points, self.lidar.n_rays)
        if self.mode == "bev":
            ground_z = self.ground_z_lidar
            return obs_modes.bev_image(frame.scan.points, frame.scan.ground, ground_z,
                                       float(cfg["bev_range"]), int(cfg["bev_cells"]))
        objects = self._in_range(frame)
        relative = objects["velocities"] - self.ego_velocity_lidar()
        return obs_modes.object_rows(objects["boxes"], relative, frame.speed,
                                     int(cfg["objects_count"]), float(cfg["objects_range"]),
                                     bool(cfg["objects_normalize"]))

    def _step_info(self) -> dict[str, Any]:
        """What ``info`` holds: fixed-size entries that vector envs can stack."""
        frame = self._frame
        return {"ego_pose": frame.pose, "time": frame.index * self.dt, "frame": frame.index,
                "speed": frame.speed, "crashed": frame.crashed}
