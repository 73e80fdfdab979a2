"""Our AB3DMOT against AB3DMOT's own 2020 tracker, row for row.

The committed fixture holds AB3DMOT's output on an invented scene (see
``tests/track/ab3dmot_v1.py`` for how it was produced); the live test runs AB3DMOT's
code from a local mirror of its repository on jittered real KITTI labels, and skips
without the mirror, filterpy or the data.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti
from flowmot.track import AB3DMOTTracker, FrameDetections
from tests.track import ab3dmot_v1

LABELS = Path("../shared/data/kitti-tracking-train-labels")


def _fixture_detections(payload: dict) -> kitti.TrackingRows:
    d = np.asarray(payload["detections"])
    n = len(d)
    return kitti.TrackingRows(
        frame=d[:, 0].astype(np.int64), track_id=np.full(n, -1), type=["Car"] * n,
        truncated=np.zeros(n), occluded=np.zeros(n),
        alpha=np.asarray(kitti.observation_angle(d[:, 4:7], d[:, 7])),
        bbox=np.full((n, 4), -1.0), dims_hwl=d[:, 1:4], location=d[:, 4:7],
        rotation_y=d[:, 7], score=d[:, 8])


def test_same_rows_as_ab3dmot_2020_on_the_committed_scene():
    payload = json.loads(ab3dmot_v1.FIXTURE.read_text())
    expected = np.asarray(payload["expected_rows"]["rows"])
    dets = _fixture_detections(payload)
    ours = ab3dmot_v1.run_ours(dets, kitti.default_calib(), int(dets.frame.max()) + 1)
    result = ab3dmot_v1.compare(ours, expected)
    assert result["only_ours"] == [] and result["only_theirs"] == []
    assert result["shared"] == len(expected) == len(ours) == 115
    assert result["position"] < 1e-9 and result["size"] < 1e-9 and result["heading"] < 1e-9


@pytest.mark.parametrize("sequence", ["0000", "0003"])
def test_same_rows_as_ab3dmot_2020_on_jittered_kitti_labels(sequence):
    if not (LABELS / "label_02" / f"{sequence}.txt").is_file():
        pytest.skip("KITTI tracking labels not available")
    classes = ab3dmot_v1.load_v1()
    if classes is None:
        pytest.skip("AB3DMOT mirror or filterpy not available")
    labels = kitti.read_tracking(LABELS / "label_02" / f"{sequence}.txt")
    calib = kitti.read_calib(LABELS / "calib" / f"{sequence}.txt")
    dets = ab3dmot_v1.jittered_detections(labels, "Car", seed=int(sequence))
    theirs = ab3dmot_v1.run_v1(classes, dets)
    ours = ab3dmot_v1.run_ours(dets, calib, int(labels.frame.max()) + 1)
    result = ab3dmot_v1.compare(ours, theirs)
    assert result["shared"] == len(theirs) > 200
    assert result["only_ours"] == [] and result["only_theirs"] == []
    assert result["position"] < 1e-9 and result["size"] < 1e-9
    # rotation_y is affine in the LiDAR yaw only up to the camera's tilt
    assert result["heading"] < 1e-5


def _one_car(x: float, z_centre: float, h: float) -> FrameDetections:
    return FrameDetections.from_boxes(np.array([[x, 0.0, z_centre, 4.0, 1.8, h, 0.0]]))


def test_frame_count_starts_at_the_first_frame_with_a_detection():
    tracker = AB3DMOTTracker()
    for _ in range(5):
        assert len(tracker.update(FrameDetections.empty())) == 0
    # frames 1-3 of AB3DMOT's count: a one-hit track is output (frame_count <= min_hits)
    assert len(tracker.update(_one_car(0.0, 1.0, 2.0))) == 1
    assert len(tracker.update(_one_car(30.0, 1.0, 2.0))) == 2  # the first coasts, one born
    assert len(tracker.update(_one_car(60.0, 1.0, 2.0))) == 2  # the first died (max_age 2)
    assert len(tracker.update(_one_car(90.0, 1.0, 2.0))) == 0  # frame_count 4: none has 3 hits


def test_the_filter_state_is_the_bottom_centre():
    tracker = AB3DMOTTracker()
    tracker.update(_one_car(0.0, 1.0, 2.0))  # bottom at z = 0
    out = tracker.update(_one_car(0.0, 1.5, 3.0))  # bottom still at 0, taller
    # bottom: predicted 0, measured 0 -> 0; h: S = 11 + 1, K = 11/12
    h = 2.0 + 11.0 / 12.0 * (3.0 - 2.0)
    assert out.boxes_lidar[0, 5] == pytest.approx(h)
    assert out.boxes_lidar[0, 2] == pytest.approx(h / 2)  # not 1 + 10011/10012 * 0.5


def test_the_fixture_follows_ab3dmot_rules_worked_by_hand():
    """The committed rows, checked against AB3DMOT's rules by hand (not through our code)."""
    payload = json.loads(ab3dmot_v1.FIXTURE.read_text())
    det = np.asarray(payload["detections"])  # frame h w l x y z ry score
    rows = {(int(r[0]), int(r[1])): np.asarray(r[2:]) for r in payload["expected_rows"]["rows"]}
    assert min(f for f, _ in rows) == 3  # nothing before the first detection
    car = [det[(det[:, 0] == f) & (np.abs(det[:, 6] - 10.0) < 2)][0, 1:8] for f in (3, 4, 5)]
    # frame 3: a newborn track is the detection (frame_count 1 <= min_hits: output at once)
    np.testing.assert_allclose(rows[(3, 1)], car[0], atol=1e-12)
    # frame 4: position K = 10011/10012 (P0 10, velocity 1e4, Q 1), size K = 11/12
    want = car[0] + np.r_[[11 / 12] * 3, [10011 / 10012] * 3, 11 / 12] * (car[1] - car[0])
    np.testing.assert_allclose(rows[(4, 1)], want, atol=1e-9)
    # frame 5: a heading flipped by pi turns the prediction by pi; K = (23/12)/(35/12)
    turned = want[6] + np.pi
    np.testing.assert_allclose(rows[(5, 1)][6], turned + 23 / 35 * (car[2][6] - turned),
                               atol=1e-9)
