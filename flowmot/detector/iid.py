"""The i.i.d. simulated detector (preset ``pointrcnn-iid``): every frame errs independently.

A stand-in for PointRCNN on simulated scans, so trackers meet the errors a
real front end makes (AB3DMOT ships PointRCNN detections for KITTI):

- **misses** grow as the object's LiDAR point count falls:
  ``p_miss = floor + (1 - floor) * exp(-n / n_half)``, always missed below
  ``min_points`` (occlusion and distance matter through ``n``);
- **localisation noise** on x, y, z, size and yaw, larger for far and sparse
  objects, and occasional **yaw flips by pi** (front/back confusion);
- **false positives**: a Poisson number per frame, some placed on static
  structures (guard rails, the obstacle closing a ramp: points labelled
  background but not ground), the rest on the ground ahead;
- **scores** on PointRCNN's logit-like scale: true positives higher, more so
  with more points, false positives lower, the two distributions overlapping,
  so a recall sweep over scores (sAMOTA) is meaningful; detections scoring
  below ``score_floor`` are dropped, as AB3DMOT's files bottom out near -0.85.

Only the KITTI detection classes are detected (Car, Pedestrian, Cyclist):
Vans and Trucks are never reported as Cars, as in KITTI's Car evaluation.

Example:
    >>> import numpy as np
    >>> det = SimulatedDetector("perfect", seed=0)
    >>> truth = GroundTruthFrame(np.array([[10, 0, 0.8, 4, 1.8, 1.6, 0.0]]), ["Car"],
    ...                          num_points=np.array([500]))
    >>> out = det.detect(truth)
    >>> out.boxes.round(3).tolist(), out.categories, out.track_ids.tolist()
    ([[10.0, 0.0, 0.8, 4.0, 1.8, 1.6, 0.0]], ['Car'], [0])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowmot.boxes import wrap_angle
from flowmot.detector.frame import GroundTruthFrame
from flowmot.errors import InputError

DETECTED_CATEGORIES = ("Car", "Pedestrian", "Cyclist")
# Size (l, w, h) [m] of false positives per category.
FP_SIZES = {"Car": (4.0, 1.7, 1.5), "Pedestrian": (0.8, 0.6, 1.7), "Cyclist": (1.7, 0.6, 1.7)}


@dataclass(frozen=True)
class DetectorPreset:
    """Error model of a simulated detector (units in brackets).

    Attributes:
        name: preset name.
        min_points: objects with fewer LiDAR points are never detected [points].
        miss_floor: miss probability of a well-observed object [].
        n_half: point count scale of the miss probability, per category [points].
        pos_sigma: x/y noise at 0 m and per 50 m of range [m].
        sparse_sigma: extra x/y noise times 1/sqrt(points) [m].
        z_sigma: [m]; size_sigma: relative noise of l, w, h [];
        yaw_sigma: [rad]; flip_prob: probability of a pi yaw flip [].
        fp_rate: mean false positives per frame []; fp_on_structures: share on structures [].
        fp_categories: probabilities of Car, Pedestrian, Cyclist for false positives.
        tp_score: (mean at few points, mean at many points, std) of true-positive scores.
        fp_score: (mean, std) of false-positive scores.
        score_floor: detections scoring below are dropped.
    """

    name: str
    min_points: int = 5
    miss_floor: float = 0.04
    n_half: dict[str, float] = field(
        default_factory=lambda: {"Car": 10.0, "Pedestrian": 5.0, "Cyclist": 6.0}
    )
    # Box noise tuned so a car's detection overlaps its truth by 3D IoU 0.77 on
    # average and >= 0.7 for 78 % of cars (PointRCNN's KITTI car AP@0.7 is ~76 %).
    pos_sigma: tuple[float, float] = (0.06, 0.08)
    sparse_sigma: float = 0.5
    z_sigma: float = 0.05
    size_sigma: float = 0.035
    yaw_sigma: float = 0.035
    flip_prob: float = 0.03
    fp_rate: float = 1.5
    fp_on_structures: float = 0.4
    fp_categories: tuple[float, float, float] = (0.6, 0.25, 0.15)
    tp_score: tuple[float, float, float] = (1.0, 6.0, 1.6)
    fp_score: tuple[float, float] = (1.0, 1.8)
    score_floor: float = -0.85


PRESETS: dict[str, DetectorPreset] = {
    "pointrcnn-iid": DetectorPreset("pointrcnn-iid"),
    "perfect": DetectorPreset(
        "perfect", min_points=5, miss_floor=0.0, n_half={}, pos_sigma=(0.0, 0.0),
        sparse_sigma=0.0, z_sigma=0.0, size_sigma=0.0, yaw_sigma=0.0, flip_prob=0.0,
        fp_rate=0.0, tp_score=(5.0, 9.0, 0.0), score_floor=-np.inf,
    ),
    "noisy": DetectorPreset(
        "noisy", min_points=8, miss_floor=0.1, n_half={"Car": 60.0, "Pedestrian": 25.0,
                                                       "Cyclist": 30.0},
        pos_sigma=(0.2, 0.3), sparse_sigma=1.2, z_sigma=0.12, size_sigma=0.1, yaw_sigma=0.1,
        flip_prob=0.08, fp_rate=4.0, tp_score=(0.5, 4.0, 1.8), fp_score=(1.2, 1.8),
    ),
}  # fmt: skip


def get_preset(name: str) -> DetectorPreset:
    """The preset called ``name``.

    Raises:
        InputError: unknown name (the message lists the presets).
    """
    if name not in PRESETS:
        raise InputError(f"unknown i.i.d. detector preset {name!r}; valid: {', '.join(PRESETS)}")
    return PRESETS[name]


@dataclass
class SimDetections:
    """Detections of one frame, LiDAR frame.

    Attributes:
        boxes: ``(K, 7)``; categories: K KITTI names; scores: ``(K,)``;
        track_ids: ``(K,)`` int64, the ground-truth track detected, -1 for false positives.
    """

    boxes: np.ndarray
    categories: list[str]
    scores: np.ndarray
    track_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.scores)


class SimulatedDetector:
    """Seeded simulated detector (see the module doc).

    Args:
        preset: a :data:`PRESETS` name or a :class:`DetectorPreset`.
        seed: random seed; the same seed and inputs give the same detections.
    """

    def __init__(self, preset: str | DetectorPreset = "pointrcnn-iid", seed: int = 0) -> None:
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        self.rng = np.random.default_rng(seed)

    def detect(self, frame: GroundTruthFrame) -> SimDetections:
        """Detections for one frame; visibility acts through ``frame.num_points`` (required),
        false positives go on the scan's static structure when it is given, else on the
        ground ahead (``frame.occluded``, ``truncated`` and the pose are not used)."""
        p = self.preset
        boxes, categories = frame.boxes, frame.categories
        if frame.num_points is None:
            raise InputError("the i.i.d. detector needs each object's LiDAR point count")
        num_points, ids = frame.num_points, frame.track_ids
        rng = self.rng
        detectable = np.array([c in DETECTED_CATEGORIES for c in categories], dtype=bool)
        n_half = np.array([p.n_half.get(c, 1.0) for c in categories], dtype=np.float64)
        with np.errstate(over="ignore"):
            p_miss = p.miss_floor + (1.0 - p.miss_floor) * np.exp(-num_points / n_half)
        u_miss = rng.uniform(size=len(boxes))
        found = detectable & (num_points >= p.min_points) & (u_miss >= p_miss)

        tp = boxes[found].copy()
        n = len(tp)
        rng_xy = np.linalg.norm(tp[:, :2], axis=1)
        sigma = p.pos_sigma[0] + p.pos_sigma[1] * rng_xy / 50.0
        sigma = sigma + p.sparse_sigma / np.sqrt(num_points[found] + 1.0)
        tp[:, :2] += rng.normal(size=(n, 2)) * sigma[:, None]
        tp[:, 2] += rng.normal(size=n) * p.z_sigma
        tp[:, 3:6] *= np.clip(1.0 + rng.normal(size=(n, 3)) * p.size_sigma, 0.5, 1.5)
        tp[:, 6] += rng.normal(size=n) * p.yaw_sigma
        flips = rng.uniform(size=n) < p.flip_prob
        tp[flips, 6] += np.pi
        tp[:, 6] = wrap_angle(tp[:, 6])
        saturation = 1.0 - np.exp(-num_points[found] / (2.0 * n_half[found]))
        mean = p.tp_score[0] + (p.tp_score[1] - p.tp_score[0]) * saturation
        tp_scores = mean + rng.normal(size=n) * p.tp_score[2]

        fp, fp_cats = self._false_positives(frame.points, frame.instance, frame.ground,
                                            frame.ground_z)
        fp_scores = p.fp_score[0] + rng.normal(size=len(fp)) * p.fp_score[1]

        all_boxes = np.concatenate([tp, fp]).reshape(-1, 7)
        all_cats = [c for c, f in zip(categories, found, strict=True) if f] + fp_cats
        all_scores = np.concatenate([tp_scores, fp_scores])
        all_ids = np.concatenate([ids[found], np.full(len(fp), -1, dtype=np.int64)])
        keep = all_scores >= p.score_floor
        return SimDetections(
            boxes=all_boxes[keep],
            categories=[c for c, k in zip(all_cats, keep, strict=True) if k],
            scores=all_scores[keep],
            track_ids=all_ids[keep],
        )

    def _false_positives(self, points_lidar, instance, ground,
                         ground_z: float) -> tuple[np.ndarray, list[str]]:
        p, rng = self.preset, self.rng
        count = int(rng.poisson(p.fp_rate)) if p.fp_rate > 0 else 0
        if count == 0:
            return np.zeros((0, 7)), []
        probs = np.asarray(p.fp_categories, dtype=np.float64)
        cats = [DETECTED_CATEGORIES[i] for i in rng.choice(3, size=count, p=probs / probs.sum())]
        structure_xy = np.zeros((0, 2))
        if points_lidar is not None and instance is not None and ground is not None:
            pts = np.asarray(points_lidar)[:, :2]
            mask = (np.asarray(instance) < 0) & ~np.asarray(ground, dtype=bool) & (pts[:, 0] > 2)
            structure_xy = pts[mask]
        out = np.zeros((count, 7))
        on_structure = rng.uniform(size=count) < p.fp_on_structures
        angle = rng.uniform(-np.deg2rad(40), np.deg2rad(40), size=count)
        dist = rng.uniform(5.0, 60.0, size=count)
        yaw = rng.uniform(-np.pi, np.pi, size=count)
        picks = rng.integers(0, max(1, len(structure_xy)), size=count)
        for k in range(count):
            l, w, h = FP_SIZES[cats[k]]
            if on_structure[k] and len(structure_xy):
                x, y = structure_xy[picks[k]]
            else:
                x, y = dist[k] * np.cos(angle[k]), dist[k] * np.sin(angle[k])
            out[k] = (x, y, ground_z + h / 2, l, w, h, yaw[k])
        return out, cats
