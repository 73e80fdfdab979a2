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
- **box-centre limit**: the centre error clipped along the box's length and width
  (``shift_limit`` of the half length / width), so a box stays on its object;
- **per-track detectability**: each track's log-odds carry a constant offset
  (``logit_track_std``), so misses gather on hard-to-see objects;
- **scores**: normal, TPs above FPs (overlapping), confident ghosts by their own law
  (``score_confident``); a TP's mean falls with its object's stationary miss rate
  (``score_miss_slope``) and in the poor-fit regime (``score_poor_fit``), and part of its
  spread can be a per-track level (``score_track_share``).

Each category draws from its own generator, seeded by the seed and the category's name, in a
fixed order: the same seed and the same frames give the same detections (byte-deterministic
files), and a category's detections do not depend on the other categories of the model (a
model of Pedestrian alone replays the pedestrians of the full model).
"""

from __future__ import annotations

import zlib

import numpy as np

from flowmot.boxes import transform_boxes, wrap_angle
from flowmot.detector.frame import GroundTruthFrame
from flowmot.detector.iid import FP_SIZES, SimDetections
from flowmot.detector.model import RANGE_EDGES, CategoryModel, DetectorModel

FOV_HALF_ANGLE = np.deg2rad(40.0)  # false positives are drawn in front of the sensor [rad]
# With a point count (live env, simulate), objects with fewer LiDAR points are never found:
# they are not labelled either (flowmot.datasets.export.MIN_LABEL_POINTS), as in KITTI.
MIN_POINTS = 5
STATE_SIZE = 15  # per-track state columns (StatefulDetector._advance)


def category_generator(seed: int, category: str) -> np.random.Generator:
    """The random stream of one category's detections: seeded by ``seed`` and the name."""
    return np.random.default_rng([seed, zlib.crc32(category.encode())])


def range_bin(range_m: np.ndarray) -> np.ndarray:
    """Index into :data:`RANGE_EDGES` of each BEV range [m]."""
    return np.clip(np.searchsorted(RANGE_EDGES, range_m, side="right") - 1, 0,
                   len(RANGE_EDGES) - 2)


def detection_probability(model: CategoryModel, range_m: np.ndarray, occluded: np.ndarray,
                          truncated: np.ndarray, track_offset: np.ndarray | None = None
                          ) -> np.ndarray:
    """Stationary probability that an object is detected, from its visibility (and its
    track's detectability offset of the log-odds, when given)."""
    logit = (np.asarray(model.logit_range)[range_bin(range_m)]
             + np.asarray(model.logit_occlusion)[np.clip(occluded, 0, 3)]
             + np.asarray(model.logit_truncation)[np.clip(truncated, 0, 2)])
    if track_offset is not None:
        logit = logit + track_offset
    return 1.0 / (1.0 + np.exp(-logit))


def track_scale(track_std: float) -> float:
    """About how much a per-track log-odds offset of std ``track_std`` flattens the
    population's detection curve: ``E[sigmoid(l + s z)] ~ sigmoid(l / track_scale(s))``
    (the logistic-normal integral's probit approximation)."""
    return float(np.sqrt(1.0 + np.pi * track_std**2 / 8.0))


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
        self._streams = {c: category_generator(seed, c) for c in model.categories}
        # track id -> [missed, z_radial, z_lateral, size bias l w h, size noise l w h]
        self._tracks: dict[int, np.ndarray] = {}
        # category -> (G, 7) ghost boxes in the anchor frame (world or sensor), and whether
        # each ghost is a confident one (scored like a true positive)
        self._ghosts: dict[str, np.ndarray] = {c: np.zeros((0, 7)) for c in model.categories}
        self._confident: dict[str, np.ndarray] = {c: np.zeros(0, bool) for c in model.categories}
        # track id -> the track's detectability (standard normal, constant over its life)
        self._detectability: dict[int, float] = {}

    def detect(self, frame: GroundTruthFrame) -> SimDetections:
        """Detections of the next frame (visibility from ``frame.occluded`` / ``truncated``
        and range; objects with fewer than :data:`MIN_POINTS` LiDAR points, when
        ``frame.num_points`` is given, are never found)."""
        boxes, ids, occ, trunc = frame.boxes, frame.track_ids, frame.occluded, frame.truncated
        categories, m = frame.categories, len(frame.boxes)
        visible = (np.ones(m, bool) if frame.num_points is None
                   else frame.num_points >= MIN_POINTS)
        out_boxes, out_cats, out_scores, out_ids = [], [], [], []
        for category, params in self.model.categories.items():
            rng = self._streams[category]  # every draw below is the category's
            rows = np.flatnonzero([c == category for c in categories])
            tp, tp_ids, tp_scores = self._true_positives(rng, params, boxes[rows], ids[rows],
                                                         occ[rows], trunc[rows], visible[rows])
            fp, confident = self._false_positives(rng, category, params, frame.points,
                                                  frame.instance, frame.ground, frame.ground_z,
                                                  frame.pose_world_lidar)
            law = np.where(confident[:, None], params.score_confident, params.score_fp)
            fp_scores = law[:, 0] + rng.normal(size=len(fp)) * law[:, 1]
            out_boxes += [tp, fp]
            out_cats += [category] * (len(tp) + len(fp))
            out_scores += [tp_scores, fp_scores]
            out_ids += [tp_ids, np.full(len(fp), -1, np.int64)]
        return SimDetections(np.concatenate(out_boxes).reshape(-1, 7), out_cats,
                             np.concatenate(out_scores) if out_scores else np.zeros(0),
                             np.concatenate(out_ids) if out_ids else np.zeros(0, np.int64))

    def _advance(self, rng: np.random.Generator, p: CategoryModel, ids: np.ndarray,
                 p_miss: np.ndarray) -> np.ndarray:
        """Step every track's state one frame (new tracks start from the stationary law).

        State columns: 0 missed, 1-2 radial / lateral AR(1), 3-5 size bias, 6-8 size noise,
        9 heading AR(1), 10 flipped, 11 poor-fit regime, 12-13 slow radial / lateral,
        14 the track's score level (standard normal, constant; 0 when unused).
        """
        n = len(ids)
        u = rng.uniform(size=(n, 3))  # miss, flip, regime
        fresh, step = rng.normal(size=(n, 11)), rng.normal(size=(n, 8))
        known = np.array([int(i) in self._tracks for i in ids], dtype=bool)
        state = np.empty((n, STATE_SIZE))
        for k in range(n):
            state[k] = self._tracks[int(ids[k])] if known[k] else np.concatenate(
                [[np.nan], fresh[k, :2], fresh[k, 2:5] * p.size_bias_std,
                 fresh[k, 5:8] * p.size_noise_std, fresh[k, 8:9], [np.nan, np.nan],
                 fresh[k, 9:11], [0.0]])
        previous = {col: np.where(known, state[:, col] > 0.5, False) for col in (0, 10, 11)}
        chains = ((0, p_miss, (p.miss_stickiness[0], p.miss_stickiness[1])),
                  (10, np.full(n, p.flip_prob), (p.flip_stickiness,) * 2),
                  (11, np.full(n, p.tail_share), (p.tail_stickiness,) * 2))
        for k, (col, rate, rho) in enumerate(chains):
            state[:, col] = u[:, k] < np.where(known, miss_probability(rate, rho, previous[col]),
                                               rate)
        for cols, phi, steps in (((1, 2), np.array([p.phi_radial, p.phi_lateral]), step[:, :2]),
                                 ((9,), np.array([p.yaw_phi]), step[:, 5:6]),
                                 ((12, 13), np.array([p.phi_slow] * 2), step[:, 6:8])):
            idx = list(cols)
            state[np.ix_(known, idx)] = (phi * state[np.ix_(known, idx)]
                                         + np.sqrt(1.0 - phi**2) * steps[known])
        state[known, 6:9] = (p.phi_size * state[known, 6:9] + np.sqrt(1.0 - p.phi_size**2)
                             * p.size_noise_std * step[known, 2:5])
        if p.score_track_share > 0:  # drawn only when used: other models keep their stream
            level = rng.normal(size=n)
            state[~known, 14] = level[~known]
        for k in range(n):
            self._tracks[int(ids[k])] = state[k]
        return state

    def _true_positives(self, rng: np.random.Generator, p: CategoryModel, boxes: np.ndarray,
                        ids: np.ndarray, occ: np.ndarray, trunc: np.ndarray,
                        visible: np.ndarray):
        n = len(boxes)
        z_noise, score_noise = rng.normal(size=n), rng.normal(size=n)
        range_m = np.hypot(boxes[:, 0], boxes[:, 1])
        p_miss = 1.0 - detection_probability(p, range_m, occ, trunc,
                                             self._track_offsets(rng, p, ids))
        state = self._advance(rng, p, ids, p_miss)
        found = ~(state[:, 0] > 0.5) & visible  # the chain runs on; too few points hide it
        tp, s = boxes[found].copy(), state[found]
        r = np.maximum(range_m[found], 1e-6)
        ux, uy = tp[:, 0] / r, tp[:, 1] / r
        bins = range_bin(r)
        scale = np.where(s[:, 11] > 0.5, p.tail_scale, p.good_fit_scale)
        fast, slow = np.sqrt(1.0 - p.slow_share), np.sqrt(p.slow_share)
        e_rad = np.asarray(p.sigma_radial)[bins] * scale * (fast * s[:, 1] + slow * s[:, 12])
        e_lat = np.asarray(p.sigma_lateral)[bins] * scale * (fast * s[:, 2] + slow * s[:, 13])
        tp[:, :2] += _limit_shift(np.column_stack([e_rad * ux - e_lat * uy,
                                                   e_rad * uy + e_lat * ux]),
                                  tp[:, 3:5], tp[:, 6], p.shift_limit)
        tp[:, 2] += p.z_std * scale * z_noise[found]
        tp[:, 3:6] *= np.clip(1.0 + s[:, 3:6] + s[:, 6:9], 0.5, 1.5)
        tp[:, 6] = wrap_angle(tp[:, 6] + p.yaw_std * scale * s[:, 9] + np.pi * (s[:, 10] > 0.5))
        share = p.score_track_share
        scores = (p.score_tp[0] + p.score_miss_slope * p_miss[found] + p.score_tp[1]
                  * (np.sqrt(share) * s[:, 14] + np.sqrt(1.0 - share) * score_noise[found])
                  + p.score_poor_fit * (s[:, 11] > 0.5))
        return tp, ids[found], scores

    def _track_offsets(self, rng: np.random.Generator, p: CategoryModel, ids: np.ndarray
                       ) -> np.ndarray | None:
        """Each track's detection log-odds offset, ``logit_track_std`` times a standard
        normal drawn when the track first appears (None when the model has none)."""
        if p.logit_track_std == 0:  # drawn only when used: other models keep their stream
            return None
        new = [int(i) for i in ids if int(i) not in self._detectability]
        for i, z in zip(new, rng.normal(size=len(new)), strict=True):
            self._detectability[i] = float(z)
        return p.logit_track_std * np.array([self._detectability[int(i)] for i in ids])

    def _false_positives(self, rng: np.random.Generator, category: str, p: CategoryModel,
                         points_lidar, instance, ground, ground_z: float,
                         pose: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """This frame's false positives and whether each is a confident ghost."""
        ghosts = self._ghosts[category]
        survive = rng.uniform(size=len(ghosts)) < p.ghost_survival
        ghosts = ghosts[survive]
        n_born, n_transient = rng.poisson(p.ghost_birth_rate), rng.poisson(p.fp_transient_rate)
        confident = np.concatenate([self._confident[category][survive],
                                    rng.uniform(size=n_born) < p.ghost_confident_share])
        self._confident[category] = confident
        born = self._new_boxes(rng, category, n_born, p, points_lidar, instance, ground,
                               ground_z)
        transient = self._new_boxes(rng, category, n_transient, p, None, None, None, ground_z)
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
        return np.concatenate([current, transient]), np.r_[confident, np.zeros(n_transient, bool)]

    def _new_boxes(self, rng: np.random.Generator, category: str, count: int,
                   p: CategoryModel, points_lidar, instance, ground, ground_z: float
                   ) -> np.ndarray:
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


def _limit_shift(shift: np.ndarray, size_lw: np.ndarray, yaw: np.ndarray, limit: float
                 ) -> np.ndarray:
    """Centre errors ``(N, 2)`` clipped along each box's length and width axes to ``limit``
    times its half length and half width."""
    c, s = np.cos(yaw), np.sin(yaw)
    along = np.clip(shift[:, 0] * c + shift[:, 1] * s, -limit * size_lw[:, 0] / 2,
                    limit * size_lw[:, 0] / 2)
    across = np.clip(-shift[:, 0] * s + shift[:, 1] * c, -limit * size_lw[:, 1] / 2,
                     limit * size_lw[:, 1] / 2)
    return np.column_stack([along * c - across * s, along * s + across * c])


def _move_boxes(boxes: np.ndarray, transform: np.ndarray) -> np.ndarray:
    return transform_boxes(boxes, transform) if len(boxes) else boxes.copy()
