"""Perception in the loop: the ``tracks`` observation mode for the RL envs (docs/rl.md).

:class:`TracksObservation` wraps an ``envs`` Drive env (``truth`` rows) and
replaces its observation by the same rows built from a tracker instead of the
ground truth: each step the scan and labels of the env
(:meth:`envs.lidar_env.LidarTrafficEnv.labels`) go through the simulated
detector (:func:`flowmot.detector.make_detector`), the tracker
(:func:`flowmot.track.make_tracker`: FlowMOT by default, AB3DMOT selectable)
is stepped one frame with this scan's non-ground points and a scene flow, and
the K nearest tracklets fill the rows: position and heading from the
tracklet's box, velocity from the tracklet's motion between its outputs.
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

from envs import DRIVE_SCENARIO_IDS, make_lidar_env
from envs.observation import object_rows
from flowmot.detector import DEFAULT_DETECTOR, GroundTruthFrame, make_detector
from flowmot.errors import InputError
from flowmot.flow.estimators import ESTIMATORS, make_estimator
from flowmot.track import FrameDetections, make_tracker

TRACKERS = ("flowmot", "ab3dmot")
# The default: the env's exact scene flow of the tracker's points (the registry's ``truth``);
# measured cheaper than the box oracle (``oracle``) here (docs/rl.md, "Speed").
DEFAULT_FLOW = "truth"
# Config of the ``...DriveTracks-v0`` ids over the Drive defaults: a level ground. The
# tracks observation removes the ground by the scan's per-point ground labels, so the
# terrain's bumps, swell and verges (envs.config) change nothing the tracker sees but cost the
# largest share of the cast (docs/rl.md, "Speed"). The KITTI-like sensor itself stays;
# pass ``config={k: envs.config.DEFAULT_CONFIG[k] for k in TRACKS_OVERRIDES}`` for the
# data envs' terrain.
TRACKS_OVERRIDES: dict[str, Any] = {"terrain_roughness": 0.0, "terrain_undulation": 0.0,
                                    "terrain_verge": 0.0}
TRACKS_IDS: dict[str, str] = {
    env_id.replace("Drive-v0", "DriveTracks-v0"): scenario
    for scenario, env_id in DRIVE_SCENARIO_IDS.items()
}


@dataclasses.dataclass(frozen=True)
class LabelledScan:
    """What the box oracle's ``for_pair(prev, frame)`` reads of a frame (the duck type of
    :class:`flowmot.track.oracle.BoxOracle`), plus the tracker's points of that frame.

    Attributes:
        points: ``(N, 3)`` the tracker's points, LiDAR frame.
        gt_boxes: ``(M, 7)`` ground-truth boxes, LiDAR frame; ``gt_ids`` their track ids.
        pose_world_lidar: ``(4, 4)`` world-from-LiDAR pose.
    """

    points: np.ndarray
    gt_boxes: np.ndarray
    gt_ids: np.ndarray
    pose_world_lidar: np.ndarray


def flow_sources() -> tuple[str, ...]:
    """Valid ``flow`` names: every registered flow estimator. Those that need the true flow
    (``truth``) get the env's exact scene flow; those that need labels and poses (the box
    oracle, ``oracle``) are built per frame pair from the env's boxes and ego poses."""
    return ESTIMATORS.names()


class TracksObservation(gym.Wrapper):
    """The ``tracks`` observation over an env whose observation is ``truth`` rows.

    Args:
        env: an ``envs`` env with ``observation="truth"`` (e.g. ``flowmot/HighwayDrive-v0``).
        tracker: ``flowmot`` or ``ab3dmot``.
        flow: see :func:`flow_sources` (default ``truth``: the exact scene flow); only
            FlowMOT uses it.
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
        if tracker not in TRACKERS:
            raise InputError(f"unknown tracker {tracker!r}; valid: {', '.join(TRACKERS)}")
        if flow not in flow_sources():
            raise InputError(f"unknown flow {flow!r}; valid: {', '.join(flow_sources())}")
        self.tracker_name, self.flow_name, self.detector_name = tracker, flow, detector
        self.detector = make_detector(detector)  # checks the name; reseeded at reset
        entry = ESTIMATORS.entry(flow)
        self._flow_from_env = bool(entry.needs_truth)
        # a per-pair estimator (the box oracle) is built for each frame pair from the two
        # frames' labels and poses; any other estimator (not the env's own flow) runs
        # inside FlowMOT on the points themselves
        self._pair_maker = make_estimator(flow) if entry.per_pair else None
        estimator = (None if self._pair_maker is not None or self._flow_from_env
                     else make_estimator(flow))
        self.tracker = make_tracker(tracker, estimator)
        cfg = base.config
        self.count = int(cfg["objects_count"])
        self.max_range = float(cfg["objects_range"])
        self.normalize = bool(cfg["objects_normalize"])
        self.roi_margin = float(roi_margin)
        self.dt = float(base.dt)
        self._seeds = np.random.default_rng()
        self._prev: LabelledScan | None = None
        self._prev_keep: np.ndarray | None = None
        self._centres: dict[int, tuple[int, np.ndarray]] = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        _, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        self.detector = make_detector(self.detector_name,
                                      seed=int(self._seeds.integers(0, 2**31 - 1)))
        self.tracker.reset()
        self._prev = None
        self._centres = {}
        self._last_boxes = np.zeros((0, 7))
        return self._perceive(info), info

    def step(self, action: Any):
        _, reward, terminated, truncated, info = self.env.step(action)
        return self._perceive(info), reward, terminated, truncated, info

    def _perceive(self, info: dict[str, Any]) -> np.ndarray:
        """Detect, track one frame, and build the rows of the K nearest tracklets."""
        base = self.env.unwrapped
        labels = base.labels(flow=False)
        scan = labels["lidar"]
        ground_z = -float(base.config["lidar_height"] or base.lidar.mount_height)
        dets = self.detector.detect(GroundTruthFrame.from_env(
            labels, ground_z, pose_world_lidar=info["ego_pose"]))
        detections = FrameDetections.from_boxes(dets.boxes, dets.scores, dets.categories)
        rois = np.concatenate([detections.boxes_lidar, self._last_boxes])
        keep = ~scan["ground"]
        keep[keep] = near_boxes(scan["points"][keep], rois, self.roi_margin)
        points = scan["points"][keep, :3].astype(np.float64)
        frame = LabelledScan(points, labels["boxes"], labels["track_ids"], info["ego_pose"])
        flow = None
        if self.tracker_name == "flowmot" and self._prev is not None:
            if self._pair_maker is not None:
                flow = self._pair_maker.for_pair(self._prev, frame).estimate(
                    self._prev.points, points)
            elif self._flow_from_env:
                flow = base.scene_flow(mask=self._prev_keep)[0]
        tracklets = self.tracker.update(detections, points=points, flow=flow)
        seen = labels["num_points"] > 0  # as the previous frame, a box without points owns none
        self._prev = dataclasses.replace(frame, gt_boxes=frame.gt_boxes[seen],
                                         gt_ids=frame.gt_ids[seen])
        self._prev_keep = keep
        self._last_boxes = tracklets.boxes_lidar
        index = int(info["frame"])
        velocities = np.zeros((len(tracklets), 2))
        centres: dict[int, tuple[int, np.ndarray]] = {}
        for k, (tid, box) in enumerate(zip(tracklets.track_ids, tracklets.boxes_lidar,
                                           strict=True)):
            last = self._centres.get(int(tid))
            if last is not None and index > last[0]:
                velocities[k] = (box[:2] - last[1]) / ((index - last[0]) * self.dt)
            centres[int(tid)] = (index, box[:2].copy())
        self._centres = centres
        return object_rows(tracklets.boxes_lidar, velocities, float(info["speed"]), self.count,
                           self.max_range, self.normalize)


def near_boxes(points: np.ndarray, boxes: np.ndarray, margin: float,
               cell: float = 1.0) -> np.ndarray:
    """Mask of the points whose x, y lie within ``margin`` of a box's circumscribed circle,
    by rasterising the circles on a ``cell``-metre grid (conservative by up to one cell).

    The grid spans the circles only; all circles are rasterised in one vectorised pass
    (the cells of each one's bounding square whose centre is within the grown radius),
    then each point looks up its cell (points off the grid are near nothing). Per point
    this is a few column operations, in the points' own dtype: the step's largest cost
    here is the number of points, ~10^5 non-ground returns a scan.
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
    grid = np.zeros(int(shape[0] * shape[1]), dtype=bool)
    grid[ii[inside] * shape[1] + jj[inside]] = True
    with np.errstate(invalid="ignore"):  # NaN casts to a negative int: off the grid
        ix = np.floor((points[:, 0] - origin[0]) / cell).astype(np.intp)
        iy = np.floor((points[:, 1] - origin[1]) / cell).astype(np.intp)
    on_grid = (ix.view(np.uintp) < shape[0]) & (iy.view(np.uintp) < shape[1])
    mask[on_grid] = grid[ix[on_grid] * shape[1] + iy[on_grid]]
    return mask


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
