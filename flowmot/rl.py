"""Perception in the loop: the ``tracks`` observation mode for the RL envs (docs/rl.md).

:class:`TracksObservation` wraps an ``envs`` Drive env (``truth`` rows) and
replaces its observation by the same rows built from a tracker instead of the
ground truth: each step the scan and labels of the env
(:meth:`envs.lidar_env.LidarTrafficEnv.labels`) go through the simulated
detector (:func:`flowmot.detector.make_detector`), the tracker (any of
``flowmot.track.TRACKERS``: FlowMOT by default) is stepped one frame by the online loop
(:class:`flowmot.online.OnlineLoop`, the one the tracking pipeline runs) with this scan's
non-ground points and a scene flow, and the K nearest tracklets fill the rows: position
and heading from the tracklet's box, velocity from the tracklet's world motion between its
outputs minus the ego's, in the current LiDAR axes (the ``truth`` rows' quantity).
The same policy can therefore be trained and evaluated on ``truth`` and on
``tracks``.

Importing this module registers ``flowmot/<Scenario>DriveTracks-v0`` (idempotently).
Those ids run on level ground (:data:`TRACKS_OVERRIDES`; the sensor and the roadside
content are the Drive defaults).

Example:
    >>> import gymnasium as gym, flowmot.rl
    >>> env = gym.make("flowmot/HighwayDriveTracks-v0", tracker="ab3dmot")
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register, registry
from numba import njit

from envs import DRIVE_SCENARIO_IDS, make_lidar_env
from envs.observation import object_rows
from flowmot.detector import DEFAULT_DETECTOR, GroundTruthFrame, make_detector
from flowmot.errors import InputError
from flowmot.flow.estimators import ESTIMATORS
from flowmot.online import Frame, OnlineLoop, as_given, flow_source
from flowmot.track import TRACKERS, FrameDetections

# The default: the env's exact scene flow of the tracker's points (the registry's ``truth``);
# measured cheaper than the box oracle (``oracle``) here (docs/rl.md, "Speed").
DEFAULT_FLOW = "truth"
# Config of the ``...DriveTracks-v0`` ids over the Drive defaults: a level ground. The
# tracks observation removes the ground by the scan's per-point ground labels, so the
# terrain's bumps, swell and verges (envs.config) change nothing the tracker sees but cost the
# largest share of the cast (docs/rl.md, "Speed"). The KITTI-like sensor itself stays;
# pass ``config={k: LidarTrafficEnv.default_config()[k] for k in TRACKS_OVERRIDES}``
# (envs.lidar_env) for the data envs' terrain.
TRACKS_OVERRIDES: dict[str, Any] = {"terrain_roughness": 0.0, "terrain_undulation": 0.0,
                                    "terrain_verge": 0.0}
TRACKS_IDS: dict[str, str] = {
    env_id.replace("Drive-v0", "DriveTracks-v0"): scenario
    for scenario, env_id in DRIVE_SCENARIO_IDS.items()
}


@dataclasses.dataclass(frozen=True)
class EnvFrame(Frame):
    """A :class:`flowmot.online.Frame` of the env, with the mask of the scan's points that
    are the tracker's points (``points`` holds those already: non-ground, near a box).

    Attributes:
        keep: ``(N_scan,)`` bool over the env's scan of this frame.
    """

    keep: np.ndarray | None = None


class EnvTruthFlow:
    """The env's exact scene flow of the previous frame's tracker points (a flow source for
    the registry's ``needs_truth`` estimators, which only a simulator can serve)."""

    cache_key = "truth"

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    def flow(self, sequence: str, prev: EnvFrame, prev_points: np.ndarray, frame: Frame,
             points: np.ndarray) -> np.ndarray:
        return self.env.unwrapped.scene_flow(mask=prev.keep)[0]


def flow_sources() -> tuple[str, ...]:
    """Valid ``flow`` names: every registered flow estimator. Those that need the true flow
    (``truth``) get the env's exact scene flow (:class:`EnvTruthFlow`); the others are the
    tracking pipeline's flow sources (``flowmot.online.flow_source``: the box oracle is
    built per frame pair from the env's boxes and ego poses)."""
    return ESTIMATORS.names()


class TracksObservation(gym.Wrapper):
    """The ``tracks`` observation over an env whose observation is ``truth`` rows.

    Args:
        env: an ``envs`` env with ``observation="truth"`` (e.g. ``flowmot/HighwayDrive-v0``).
        tracker: a registered tracker (``flowmot.track.TRACKERS``).
        flow: see :func:`flow_sources` (default ``truth``: the exact scene flow); only
            trackers with ``uses_flow`` get it.
        detector: a :mod:`flowmot.detector` preset name or model JSON file.
        roi_margin: the tracker gets only the non-ground points within this many metres
            of a detection of this frame or a tracklet of the last (its regions of
            interest; points elsewhere cannot move a tracklet), which keeps a step cheap.

    Raises:
        InputError: an unknown tracker, flow source or detector, or an env not in
            ``truth`` mode.
    """

    def __init__(self, env: gym.Env, tracker: str = "flowmot", flow: str = DEFAULT_FLOW,
                 detector: str = DEFAULT_DETECTOR, roi_margin: float = 2.0) -> None:
        super().__init__(env)
        base = env.unwrapped
        if getattr(base, "mode", None) != "truth":
            raise InputError("the tracks observation wraps an env with observation='truth'")
        uses_flow = bool(TRACKERS.entry(tracker).uses_flow)  # checks the tracker's name
        if flow not in flow_sources():
            raise InputError(f"unknown flow {flow!r}; valid: {', '.join(flow_sources())}")
        self.tracker_name, self.flow_name, self.detector_name = tracker, flow, detector
        self.detector = make_detector(detector)  # checks the name; reseeded at reset
        self.flow_source = None
        if uses_flow:
            self.flow_source = (EnvTruthFlow(env) if ESTIMATORS.entry(flow).needs_truth
                                else flow_source(flow))
        cfg = base.config
        self.count = int(cfg["objects_count"])
        self.max_range = float(cfg["objects_range"])
        self.normalize = bool(cfg["objects_normalize"])
        self.roi_margin = float(roi_margin)
        self.dt = float(base.dt)
        self._seeds = np.random.default_rng()
        self._new_loop()

    def _new_loop(self) -> None:
        """A fresh tracker in a fresh online loop (start of an episode)."""
        self.tracker = TRACKERS.create(self.tracker_name)
        self.loop = OnlineLoop(self.tracker, self.flow_source, sequence="env", prepare=as_given)
        self._last_boxes = np.zeros((0, 7))
        self._centres: dict[int, tuple[int, np.ndarray]] = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        _, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        self.detector = make_detector(self.detector_name,
                                      seed=int(self._seeds.integers(0, 2**31 - 1)))
        self._new_loop()
        return self._perceive(info), info

    def step(self, action: Any):
        _, reward, terminated, truncated, info = self.env.step(action)
        return self._perceive(info), reward, terminated, truncated, info

    def _frame(self, info: dict[str, Any]) -> EnvFrame:
        """This step's frame: the detections and the tracker's points (non-ground, near a
        detection of this frame or a tracklet of the last)."""
        base = self.env.unwrapped
        labels = base.labels(flow=False)
        scan = labels["lidar"]
        dets = self.detector.detect(GroundTruthFrame.from_env(
            labels, base.ground_z_lidar, pose_world_lidar=info["ego_pose"]))
        detections = FrameDetections.from_boxes(dets.boxes, dets.scores, dets.categories)
        rois = np.concatenate([detections.boxes_lidar, self._last_boxes])
        # row gathers (np.take): ~10x cheaper than boolean masks on (N, 4) rows
        rows = np.flatnonzero(~scan["ground"])
        candidates = np.take(scan["points"], rows, axis=0)  # the non-ground points
        rows = rows[near_boxes(candidates, rois, self.roi_margin)]
        keep = np.zeros(len(scan["ground"]), dtype=bool)
        keep[rows] = True
        points = np.take(scan["points"], rows, axis=0)[:, :3].astype(np.float64)
        return EnvFrame(int(info["frame"]), detections, points, labels["boxes"],
                        labels["track_ids"], info["ego_pose"], keep=keep)

    def _perceive(self, info: dict[str, Any]) -> np.ndarray:
        """Detect, track one frame, and build the rows of the K nearest tracklets."""
        frame = self._frame(info)
        tracklets = self.loop.step(frame).tracklets
        self._last_boxes = tracklets.boxes_lidar
        velocities = self._velocities(frame, tracklets.track_ids, tracklets.boxes_lidar)
        return object_rows(tracklets.boxes_lidar, velocities, float(info["speed"]), self.count,
                           self.max_range, self.normalize)

    def _velocities(self, frame: Frame, track_ids: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """``(T, 2)`` velocity of each tracklet relative to the ego, in this frame's LiDAR
        axes [m/s] — the quantity of the ``truth`` rows (the object's world velocity minus
        the ego's, both turned into the current LiDAR axes).

        The tracklet's world velocity is its box centre's world displacement since its last
        output (centres taken to the world with each frame's pose) over the time between;
        the ego's is the env's (``ego_velocity_lidar``, which the truth rows subtract too).
        Differencing LiDAR-frame centres instead would add the sensor's turn to every
        velocity (``omega x r``: metres a second on a roundabout). 0 on a tracklet's first
        output.
        """
        pose = np.asarray(frame.pose_world_lidar, dtype=np.float64)
        world = boxes[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        ego = self.env.unwrapped.ego_velocity_lidar()[:2]
        velocities = np.zeros((len(boxes), 2))
        centres: dict[int, tuple[int, np.ndarray]] = {}
        for k, tid in enumerate(track_ids.tolist()):
            last = self._centres.get(int(tid))
            if last is not None and frame.index > last[0]:
                moved = (world[k] - last[1]) / ((frame.index - last[0]) * self.dt)
                velocities[k] = (moved @ pose[:3, :3])[:2] - ego
            centres[int(tid)] = (frame.index, world[k])
        self._centres = centres
        return velocities


def near_boxes(points: np.ndarray, boxes: np.ndarray, margin: float,
               cell: float = 1.0) -> np.ndarray:
    """Mask of the points whose x, y lie within ``margin`` of a box's circumscribed circle,
    by rasterising the circles on a ``cell``-metre grid (conservative by up to one cell).

    The grid spans the circles only; all circles are rasterised in one vectorised pass
    (the cells of each one's bounding square whose centre is within the grown radius),
    then each point looks up its cell (points off the grid are near nothing) in one
    compiled pass: the step's largest cost here is the number of points, ~10^5
    non-ground returns a scan.
    """
    points = np.asarray(points)
    mask = np.zeros(len(points), dtype=bool)
    if len(boxes) == 0 or len(points) == 0:
        return mask
    radius = np.hypot(boxes[:, 3], boxes[:, 4]) / 2 + margin + cell
    origin = (boxes[:, :2] - radius[:, None]).min(axis=0) - cell
    shape = np.floor(((boxes[:, :2] + radius[:, None]).max(axis=0) - origin) / cell
                     ).astype(np.int64) + 2
    low = np.floor((boxes[:, :2] - radius[:, None] - origin) / cell).astype(np.int64)
    high = np.floor((boxes[:, :2] + radius[:, None] - origin) / cell).astype(np.int64) + 1
    span = high - low  # cells along x, y of each circle's bounding square (on the grid)
    per_box = span[:, 0] * span[:, 1]
    owner = np.repeat(np.arange(len(boxes)), per_box)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    ii = low[owner, 0] + k // span[owner, 1]
    jj = low[owner, 1] + k % span[owner, 1]
    centre = origin + (np.c_[ii, jj] + 0.5) * cell
    inside = np.hypot(*(centre - boxes[owner, :2]).T) <= radius[owner]
    grid = np.zeros((int(shape[0]), int(shape[1])), dtype=bool)
    grid[ii[inside], jj[inside]] = True
    _look_up_cells(points, float(origin[0]), float(origin[1]), float(cell), grid, mask)
    return mask


@njit(cache=True, nogil=True)
def _look_up_cells(points, x0, y0, cell, grid, mask):
    """``mask[n]`` = the grid cell of point ``n``'s x, y (``floor((x - x0) / cell)``, in
    float64), False off the grid or for NaN: one pass instead of numpy's six over the
    points."""
    nx, ny = grid.shape
    for n in range(len(points)):
        fx = np.floor((np.float64(points[n, 0]) - x0) / cell)
        fy = np.floor((np.float64(points[n, 1]) - y0) / cell)
        if 0.0 <= fx < nx and 0.0 <= fy < ny:
            mask[n] = grid[int(fx), int(fy)]


def make_tracks_env(scenario: str = "highway", config: dict[str, Any] | None = None,
                    tracker: str = "flowmot", flow: str = DEFAULT_FLOW,
                    detector: str = DEFAULT_DETECTOR,
                    render_mode: str | None = None) -> TracksObservation:
    """A Drive env of ``scenario`` observed through a tracker (the registered entry point);
    ``config`` overrides the Drive defaults and :data:`TRACKS_OVERRIDES`."""
    env = make_lidar_env(scenario, {**TRACKS_OVERRIDES, **(config or {}), "observation": "truth"},
                         render_mode, drive=True)
    return TracksObservation(env, tracker=tracker, flow=flow, detector=detector)


def register_tracks_envs() -> None:
    """Register every id of :data:`TRACKS_IDS` not registered yet."""
    for env_id, scenario in TRACKS_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point="flowmot.rl:make_tracks_env",
                     kwargs={"scenario": scenario}, disable_env_checker=True)


register_tracks_envs()
