"""The simulated detector: presets, seeding, miss model, noise, false positives, scores."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flowmot.detector import GroundTruthFrame
from flowmot.detector.iid import PRESETS, SimulatedDetector, get_preset
from flowmot.errors import InputError


def _objects(n: int, points: int, category: str = "Car"):
    boxes = np.zeros((n, 7))
    boxes[:, 0] = np.linspace(5, 60, n)
    boxes[:, 1] = np.linspace(-10, 10, n)
    boxes[:, 2] = -0.9
    boxes[:, 3:6] = (4.0, 1.7, 1.5)
    return boxes, [category] * n, np.full(n, points)


def test_perfect_returns_the_truth_for_observed_objects():
    boxes, cats, npts = _objects(10, 50)
    npts[3] = 4  # under 5 LiDAR points: not labelled, and not detected even by "perfect"
    cats[5] = "Van"  # not a KITTI detection class
    out = SimulatedDetector("perfect", seed=0).detect(
        GroundTruthFrame(boxes, cats, np.arange(100, 110), npts))
    expected = [i for i in range(10) if i not in (3, 5)]
    np.testing.assert_array_equal(out.track_ids, np.arange(100, 110)[expected])
    np.testing.assert_allclose(out.boxes, boxes[expected])
    assert out.categories == ["Car"] * 8


def test_same_seed_same_detections_other_seed_differs():
    boxes, cats, npts = _objects(30, 40)
    a = SimulatedDetector(seed=3).detect(GroundTruthFrame(boxes, cats, num_points=npts))
    b = SimulatedDetector(seed=3).detect(GroundTruthFrame(boxes, cats, num_points=npts))
    c = SimulatedDetector(seed=4).detect(GroundTruthFrame(boxes, cats, num_points=npts))
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert len(a) != len(c) or not np.array_equal(a.boxes, c.boxes)


def test_miss_probability_grows_as_points_fall():
    preset = get_preset("pointrcnn-iid")
    rates = []
    for points in (6, 10, 40, 300):
        boxes, cats, npts = _objects(3000, points)
        det = SimulatedDetector(replace(preset, fp_rate=0.0, score_floor=-np.inf), seed=1)
        found = len(det.detect(GroundTruthFrame(boxes, cats, num_points=npts))) / 3000
        n_half = preset.n_half["Car"]
        expected = 1 - (preset.miss_floor + (1 - preset.miss_floor) * np.exp(-points / n_half))
        assert found == pytest.approx(expected, abs=0.03)
        rates.append(found)
    assert rates == sorted(rates) and rates[0] < 0.5 and rates[-1] > 0.9
    boxes, cats, npts = _objects(100, preset.min_points - 1)
    quiet = SimulatedDetector(replace(preset, fp_rate=0.0), seed=0)
    # below min_points: never found
    assert len(quiet.detect(GroundTruthFrame(boxes, cats, num_points=npts))) == 0


def test_noise_and_yaw_flips():
    preset = replace(
        get_preset("pointrcnn-iid"),
        fp_rate=0.0,
        miss_floor=0.0,
        score_floor=-np.inf,
        flip_prob=0.1,
    )
    boxes, cats, npts = _objects(4000, 10_000)
    out = SimulatedDetector(preset, seed=2).detect(GroundTruthFrame(boxes, cats, num_points=npts))
    truth = boxes[out.track_ids]
    err_xy = out.boxes[:, :2] - truth[:, :2]
    assert 0.05 < err_xy.std() < 0.4
    dyaw = np.abs(np.angle(np.exp(1j * (out.boxes[:, 6] - truth[:, 6]))))
    flipped = dyaw > np.pi / 2
    assert flipped.mean() == pytest.approx(0.1, abs=0.02)
    assert np.abs(out.boxes[:, 3:6] / truth[:, 3:6] - 1).max() < 0.5


def test_scores_separate_true_and_false_positives_imperfectly():
    preset = replace(get_preset("pointrcnn-iid"), fp_rate=20.0, score_floor=-np.inf)
    boxes, cats, npts = _objects(200, 80)
    det = SimulatedDetector(preset, seed=5)
    tp, fp = [], []
    for _ in range(20):
        out = det.detect(GroundTruthFrame(boxes, cats, num_points=npts))
        tp.extend(out.scores[out.track_ids >= 0])
        fp.extend(out.scores[out.track_ids < 0])
    tp, fp = np.array(tp), np.array(fp)
    auc = (tp[:, None] > fp[None, :]).mean()  # P(score_TP > score_FP)
    assert 0.75 < auc < 0.999
    assert (fp > np.median(tp)).any()  # some false positives beat typical true positives


def test_false_positives_on_structures():
    preset = replace(get_preset("noisy"), fp_rate=30.0, fp_on_structures=1.0)
    rail = np.column_stack([np.linspace(10, 40, 200), np.full(200, -6.0), np.full(200, -1.2)])
    points = np.concatenate([rail, np.zeros((200, 1))], axis=1).astype(np.float32)
    instance = np.full(200, -1, np.int32)
    ground = np.zeros(200, bool)
    out = SimulatedDetector(preset, seed=0).detect(GroundTruthFrame(
        np.zeros((0, 7)), [], num_points=np.zeros(0), points=points, instance=instance,
        ground=ground, ground_z=-1.73))
    assert len(out) > 10 and (out.track_ids == -1).all()
    np.testing.assert_allclose(out.boxes[:, 1], -6.0)
    assert out.boxes[:, 0].min() >= 10 and out.boxes[:, 0].max() <= 40
    np.testing.assert_allclose(out.boxes[:, 2] - out.boxes[:, 5] / 2, -1.73)


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(InputError, match="pointrcnn-iid, perfect, noisy"):
        SimulatedDetector("pointpillars")
    assert set(PRESETS) == {"pointrcnn-iid", "perfect", "noisy"}


def test_pointrcnn_like_box_accuracy_is_near_pointrcnn():
    """Detected cars overlap their truth about as PointRCNN's do (car AP@0.7 ~ 76 %)."""
    from flowmot.boxes import iou3d

    rng = np.random.default_rng(0)
    n = 2000
    rng_m, azimuth = rng.uniform(5, 70, n), rng.uniform(-0.7, 0.7, n)
    boxes = np.column_stack(
        [
            rng_m * np.cos(azimuth),
            rng_m * np.sin(azimuth),
            np.full(n, -0.95),
            np.full(n, 3.9),
            np.full(n, 1.6),
            np.full(n, 1.56),
            rng.uniform(-3, 3, n),
        ]
    )
    points = np.clip(8e4 / rng_m**1.5 * rng.uniform(0.3, 1, n), 5, 3000)
    preset = replace(
        get_preset("pointrcnn-iid"),
        fp_rate=0.0,
        miss_floor=0.0,
        n_half={"Car": 1e-9},
        flip_prob=0.0,
        score_floor=-np.inf,
    )
    out = SimulatedDetector(preset, seed=1).detect(GroundTruthFrame(
        boxes, ["Car"] * n, np.arange(n), num_points=points))
    overlap = iou3d(out.boxes, boxes[out.track_ids]).diagonal()
    assert 0.72 < overlap.mean() < 0.82
    assert 0.70 < (overlap >= 0.7).mean() < 0.86
