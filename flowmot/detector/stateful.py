"""The stateful simulated detector: errors that persist from frame to frame, like PointRCNN's.

Per ground-truth track it keeps a state, so one call per frame (in frame order) gives:

- **misses** from a two-state Markov chain: the stationary miss rate
  ``m = 1 - sigmoid(logit_range[r] + logit_occlusion[o] + logit_truncation[t])`` depends on
  visibility (range bin, KITTI occlusion and truncation levels), and the chain's stickiness
  ``rho`` makes misses come in runs (:class:`~flowmot.detector.model.CategoryModel`);
- **box-centre error** as AR(1) processes along and across the line of sight, std per
  range bin, lag-1 correlation ``phi``; a per-track **size bias** plus AR(1) size noise;
  i.i.d. z and yaw noise and rare pi yaw flips;
- **false positives** of two kinds per category: transient ones (one frame) and *ghosts*
  that are born at a rate, live a geometric number of frames and stay where they were born
  (anchored to static structure in the world frame when the scan and the ego pose are given,
  else fixed in the sensor frame);
- **scores**: normal, TPs above FPs (overlapping).

Every draw comes from one seeded generator in a fixed order, so the same seed and the same
frames give the same detections (byte-deterministic files).
"""

from __future__ import annotations

import numpy as np

from flowmot.boxes import as_boxes, transform_boxes, wrap_angle
from flowmot.detector.iid import FP_SIZES, SimDetections
from flowmot.detector.model import RANGE_EDGES, CategoryModel, DetectorModel
from flowmot.errors import InputError

FOV_HALF_ANGLE = np.deg2rad(40.0)  # false positives are drawn in front of the sensor [rad]
# With a point count (live env, simulate), objects with fewer LiDAR points are never found:
# they are not labelled either (flowmot.datasets.export.MIN_LABEL_POINTS), as in KITTI.
MIN_POINTS = 5


def range_bin(range_m: np.ndarray) -> np.ndarray:
    """Index into :data:`RANGE_EDGES` of each BEV range [m]."""
    return np.clip(np.searchsorted(RANGE_EDGES, range_m, side="right") - 1, 0,
                   len(RANGE_EDGES) - 2)


def detection_probability(model: CategoryModel, range_m: np.ndarray, occluded: np.ndarray,
                          truncated: np.ndarray) -> np.ndarray:
    """Stationary probability that an object is detected, from its visibility."""
    logit = (np.asarray(model.logit_range)[range_bin(range_m)]
             + np.asarray(model.logit_occlusion)[np.clip(occluded, 0, 3)]
             + np.asarray(model.logit_truncation)[np.clip(truncated, 0, 2)])
    return 1.0 / (1.0 + np.exp(-logit))


def stickiness(p_miss: np.ndarray, rho: tuple[float, float]) -> np.ndarray:
    """The chain's rho at each stationary miss rate: linear from ``rho[0]`` to ``rho[1]``."""
    return rho[0] + (rho[1] - rho[0]) * p_miss


def miss_probability(p_miss: np.ndarray, rho: tuple[float, float],
                     previous_missed: np.ndarray | None) -> np.ndarray:
    """P(miss now) of the two-state chain given the previous state (None: a new track)."""
    if previous_missed is None:
        return p_miss
    r = stickiness(p_miss, rho)
    return np.where(previous_missed, p_miss + r * (1.0 - p_miss), p_miss * (1.0 - r))


class StatefulDetector:
    """Seeded stateful detector over a :class:`DetectorModel` (see the module doc).

    Call :meth:`detect` once per frame, in order; one instance per sequence.
    """

    def __init__(self, model: DetectorModel, seed: int = 0) -> None:
        self.model = model
        self.rng = np.random.default_rng(seed)
        # track id -> [missed, z_radial, z_lateral, size bias l w h, size noise l w h]
        self._tracks: dict[int, np.ndarray] = {}
        # category -> (G, 7) ghost boxes in the anchor frame (world or sensor)
        self._ghosts: dict[str, np.ndarray] = {c: np.zeros((0, 7)) for c in model.categories}

    def detect(
        self,
        boxes_lidar: np.ndarray,
        categories: list[str],
        num_points: np.ndarray | None = None,
        track_ids: np.ndarray | None = None,
        points_lidar: np.ndarray | None = None,
        instance: np.ndarray | None = None,
        ground: np.ndarray | None = None,
        ground_z: float = -1.73,
        occluded: np.ndarray | None = None,
        truncated: np.ndarray | None = None,
        pose_world_lidar: np.ndarray | None = None,
    ) -> SimDetections:
        """Detections of the next frame.

        Args:
            boxes_lidar: ``(M, 7)`` ground-truth boxes, LiDAR frame.
            categories: M KITTI names (others than the model's categories are never found).
            num_points: ``(M,)`` LiDAR points per object, or None (replay on labels): objects
                with fewer than :data:`MIN_POINTS` are never found; otherwise visibility
                comes from ``occluded`` / ``truncated`` and range.
            track_ids: ``(M,)`` ground-truth track ids (default 0..M-1): the state key.
            points_lidar, instance, ground: the scan; ghosts are born on static non-ground
                points when given, else anywhere in front of the sensor.
            ground_z: ground height in the LiDAR frame [m] (false positives stand on it).
            occluded, truncated: ``(M,)`` KITTI levels (default 0).
            pose_world_lidar: 4x4 ego pose; with it ghosts stay put in the world.
        """
        boxes = as_boxes(boxes_lidar, "boxes_lidar")
        m = len(boxes)
        ids = np.arange(m) if track_ids is None else np.asarray(track_ids, np.int64).reshape(-1)
        occ = np.zeros(m, np.int64) if occluded is None else np.asarray(occluded, np.int64)
        trunc = np.zeros(m, np.int64) if truncated is None else np.asarray(truncated, np.int64)
        if not (len(categories) == len(ids) == len(occ) == len(trunc) == m):
            raise InputError(f"detect: {m} boxes, {len(categories)} categories, {len(ids)} ids, "
                             f"{len(occ)} occlusion and {len(trunc)} truncation levels")
        visible = (np.ones(m, bool) if num_points is None
                   else np.asarray(num_points).reshape(-1) >= MIN_POINTS)
        out_boxes, out_cats, out_scores, out_ids = [], [], [], []
        for category, params in self.model.categories.items():
            rows = np.flatnonzero([c == category for c in categories])
            tp, tp_ids, tp_scores = self._true_positives(params, boxes[rows], ids[rows],
                                                         occ[rows], trunc[rows], visible[rows])
            fp = self._false_positives(category, params, points_lidar, instance, ground,
                                       ground_z, pose_world_lidar)
            fp_scores = params.score_fp[0] + self.rng.normal(size=len(fp)) * params.score_fp[1]
            out_boxes += [tp, fp]
            out_cats += [category] * (len(tp) + len(fp))
            out_scores += [tp_scores, fp_scores]
            out_ids += [tp_ids, np.full(len(fp), -1, np.int64)]
        return SimDetections(np.concatenate(out_boxes).reshape(-1, 7), out_cats,
                             np.concatenate(out_scores) if out_scores else np.zeros(0),
                             np.concatenate(out_ids) if out_ids else np.zeros(0, np.int64))

    def _true_positives(self, p: CategoryModel, boxes: np.ndarray, ids: np.ndarray,
                        occ: np.ndarray, trunc: np.ndarray, visible: np.ndarray):
        rng, n = self.rng, len(boxes)
        u, fresh, step = rng.uniform(size=n), rng.normal(size=(n, 8)), rng.normal(size=(n, 5))
        noise = rng.normal(size=(n, 2))
        flip_u = rng.uniform(size=n)
        score_noise = rng.normal(size=n)
        range_m = np.hypot(boxes[:, 0], boxes[:, 1])
        p_miss = 1.0 - detection_probability(p, range_m, occ, trunc)
        known = np.array([int(i) in self._tracks for i in ids], dtype=bool)
        state = np.empty((n, 9))
        for k in range(n):  # a new track starts from its stationary distribution
            state[k] = self._tracks[int(ids[k])] if known[k] else np.concatenate(
                [[np.nan], fresh[k, :2], fresh[k, 2:5] * p.size_bias_std,
                 fresh[k, 5:8] * p.size_noise_std])
        chained = miss_probability(p_miss, p.miss_stickiness, state[:, 0] > 0.5)
        missed = u < np.where(known, chained, p_miss)
        state[:, 0] = missed
        phi = np.array([p.phi_radial, p.phi_lateral])
        state[known, 1:3] = (phi * state[known, 1:3]
                             + np.sqrt(1.0 - phi**2) * step[known, :2])
        state[known, 6:9] = (p.phi_size * state[known, 6:9] + np.sqrt(1.0 - p.phi_size**2)
                             * p.size_noise_std * step[known, 2:5])
        for k in range(n):
            self._tracks[int(ids[k])] = state[k]

        found = ~missed & visible  # the chain runs on; too few points hide the object
        tp, s = boxes[found].copy(), state[found]
        r = np.maximum(range_m[found], 1e-6)
        ux, uy = tp[:, 0] / r, tp[:, 1] / r
        bins = range_bin(r)
        e_rad = np.asarray(p.sigma_radial)[bins] * s[:, 1]
        e_lat = np.asarray(p.sigma_lateral)[bins] * s[:, 2]
        tp[:, 0] += e_rad * ux - e_lat * uy
        tp[:, 1] += e_rad * uy + e_lat * ux
        tp[:, 2] += p.z_std * noise[found, 0]
        tp[:, 3:6] *= np.clip(1.0 + s[:, 3:6] + s[:, 6:9], 0.5, 1.5)
        tp[:, 6] = wrap_angle(tp[:, 6] + p.yaw_std * noise[found, 1]
                              + np.pi * (flip_u[found] < p.flip_prob))
        scores = p.score_tp[0] + p.score_tp[1] * score_noise[found]
        return tp, ids[found], scores

    def _false_positives(self, category: str, p: CategoryModel, points_lidar, instance, ground,
                         ground_z: float, pose: np.ndarray | None) -> np.ndarray:
        rng = self.rng
        ghosts = self._ghosts[category]
        survive = rng.uniform(size=len(ghosts)) < p.ghost_survival
        ghosts = ghosts[survive]
        n_born, n_transient = rng.poisson(p.ghost_birth_rate), rng.poisson(p.fp_transient_rate)
        born = self._new_boxes(category, n_born, p, points_lidar, instance, ground, ground_z)
        transient = self._new_boxes(category, n_transient, p, None, None, None, ground_z)
        jitter = rng.normal(size=(len(ghosts) + n_born, 2)) * p.ghost_jitter
        if pose is not None:  # ghosts live in the world frame; born ones arrive in the sensor's
            pose = np.asarray(pose, dtype=np.float64)
            born = _move_boxes(born, pose)
            self._ghosts[category] = np.concatenate([ghosts, born])
            current = _move_boxes(self._ghosts[category], np.linalg.inv(pose))
        else:
            self._ghosts[category] = np.concatenate([ghosts, born])
            current = self._ghosts[category].copy()
        current[:, :2] += jitter
        return np.concatenate([current, transient])

    def _new_boxes(self, category: str, count: int, p: CategoryModel, points_lidar, instance,
                   ground, ground_z: float) -> np.ndarray:
        rng = self.rng
        angle = rng.uniform(-FOV_HALF_ANGLE, FOV_HALF_ANGLE, size=count)
        dist = rng.uniform(p.fp_range[0], p.fp_range[1], size=count)
        yaw = rng.uniform(-np.pi, np.pi, size=count)
        scale = np.clip(1.0 + 0.05 * rng.normal(size=(count, 3)), 0.8, 1.2)
        xy = np.stack([dist * np.cos(angle), dist * np.sin(angle)], axis=1).reshape(-1, 2)
        if points_lidar is not None and instance is not None and ground is not None and count:
            pts = np.asarray(points_lidar)[:, :2]
            r = np.hypot(pts[:, 0], pts[:, 1])
            static = ((np.asarray(instance) < 0) & ~np.asarray(ground, dtype=bool)
                      & (r >= p.fp_range[0]) & (r <= p.fp_range[1])
                      & (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) <= FOV_HALF_ANGLE))
            candidates = pts[static]
            picks = rng.integers(0, max(1, len(candidates)), size=count)
            if len(candidates):
                xy = candidates[picks].astype(np.float64)
        size = np.asarray(FP_SIZES[category], dtype=np.float64) * scale
        z = np.full(count, ground_z) + size[:, 2] / 2
        return np.column_stack([xy, z, size, yaw]).reshape(-1, 7)


def _move_boxes(boxes: np.ndarray, transform: np.ndarray) -> np.ndarray:
    return transform_boxes(boxes, transform) if len(boxes) else boxes.copy()
