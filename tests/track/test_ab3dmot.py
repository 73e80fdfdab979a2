"""AB3DMOT baseline: Kalman filter vs hand-computed values, orientation correction, lifecycle."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.track import AB3DMOTTracker, FrameDetections, correct_orientation, kalman
from tests.track.scenarios import gt_to_track, id_switches, moving_objects, run


def test_predict_from_p0_matches_hand_values():
    x, p = kalman.initial_state(np.array([[1.0, 2.0, 3.0, 0.5, 4.0, 1.8, 1.5]]))
    x[0, 7:] = [0.5, -1.0, 0.0]
    x1, p1 = kalman.predict(x, p, kalman.transition_matrix(1.0))
    np.testing.assert_allclose(x1[0], [1.5, 1.0, 3.0, 0.5, 4.0, 1.8, 1.5, 0.5, -1.0, 0.0])
    # position: 10 + 1e4 (velocity) + 1 (Q); cross term 1e4; velocity 1e4 + 0.01; others 10 + 1
    assert p1[0, 0, 0] == pytest.approx(10011.0)
    assert p1[0, 0, 7] == pytest.approx(1e4) and p1[0, 7, 0] == pytest.approx(1e4)
    assert p1[0, 7, 7] == pytest.approx(10000.01)
    assert p1[0, 3, 3] == pytest.approx(11.0) and p1[0, 6, 6] == pytest.approx(11.0)
    assert p1[0, 0, 1] == 0.0


def test_update_after_predict_matches_hand_values():
    x, p = kalman.initial_state(np.zeros((1, 7)))
    x, p = kalman.predict(x, p, kalman.transition_matrix(1.0))
    z = np.array([[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    x2, p2 = kalman.update(x, p, z)
    # per axis the filter is 2-D [pos, vel]: S = 10012, K = [10011, 10000] / 10012
    assert x2[0, 0] == pytest.approx(2.0 * 10011 / 10012)
    assert x2[0, 7] == pytest.approx(2.0 * 10000 / 10012)
    # l (no velocity): S = 12, K = 11/12
    assert x2[0, 4] == pytest.approx(11.0 / 12.0)
    assert p2[0, 0, 0] == pytest.approx(10011 / 10012)  # P - K S K^T = 10011 - 10011^2/10012
    assert p2[0, 7, 7] == pytest.approx(10000.01 - 1e8 / 10012)
    assert p2[0, 0, 7] == pytest.approx(1e4 - 10011 * 1e4 / 10012)
    assert p2[0, 4, 4] == pytest.approx(11 / 12)


def test_batched_update_equals_textbook_formula():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 10, 10))
    p = a @ a.transpose(0, 2, 1) + np.eye(10)
    x, z = rng.normal(size=(5, 10)), rng.normal(size=(5, 7))
    x2, p2 = kalman.update(x, p, z)
    h = kalman.H
    for i in range(5):
        k = p[i] @ h.T @ np.linalg.inv(h @ p[i] @ h.T + kalman.R)
        np.testing.assert_allclose(x2[i], x[i] + k @ (z[i] - h @ x[i]), atol=1e-9)
        np.testing.assert_allclose(p2[i], (np.eye(10) - k @ h) @ p[i], atol=1e-8)


@pytest.mark.parametrize(
    "pred, obs, expected",
    [
        (0.0, 0.1, 0.0),  # close: unchanged
        (0.0, np.pi - 0.1, np.pi),  # flipped detection: prediction turned by pi (and +2pi)
        (0.0, -(np.pi - 0.1), -np.pi),  # flipped the other way
        (3.0, -3.0, 3.0 - 2 * np.pi),  # across the +-pi seam: shifted by 2pi, not turned
        (1.0, 1.0 + np.pi / 2 + 0.2, 1.0 + np.pi),  # just past 90 degrees: turned
        (1.0, 1.0 + np.pi / 2 - 0.2, 1.0),  # just under 90 degrees: unchanged
        (7.0, 0.8, 7.0 - 2 * np.pi),  # unwrapped prediction is wrapped first
    ],
)
def test_orientation_correction_cases(pred, obs, expected):
    assert float(correct_orientation(pred, obs)) == pytest.approx(expected)


@settings(max_examples=200, deadline=None)
@given(st.floats(-10, 10), st.floats(-np.pi, np.pi - 1e-9))
def test_orientation_correction_properties(pred, obs):
    out = float(correct_orientation(pred, obs))
    assert abs(obs - out) <= np.pi / 2 + 1e-9
    turns = (out - pred) / np.pi  # only whole half-turns are added
    assert abs(turns - round(turns)) < 1e-9


@pytest.mark.parametrize("turning", [False, True])
def test_perfect_detections_zero_switches(turning):
    starts = [(10.0, 0.0, 0.0), (20.0, 6.0, np.pi / 2), (15.0, -8.0, -2.5)]
    rates = [0.08, -0.1, 0.05] if turning else None
    scn = moving_objects(25, starts, speeds=[1.5, 1.0, 0.8], yaw_rates=rates)
    outputs = run(AB3DMOTTracker(), scn, flow="none")
    mapping = gt_to_track(scn, outputs)
    assert id_switches(mapping) == 0
    assert all(set(m) == {0, 1, 2} for m in mapping)
    assert all((out.detection_index >= 0).all() for out in outputs)


@pytest.mark.parametrize("gap, kept", [(1, True), (2, False)])
def test_gap_within_max_age_keeps_id(gap, kept):
    # AB3DMOT: a track dies once time_since_update >= max_age (2): one missed frame survives
    scn = moving_objects(20, [(10.0, 0.0, 0.3)], speeds=[1.0])
    outputs = run(AB3DMOTTracker(), scn, flow="none", drop={f: {0} for f in range(8, 8 + gap)})
    assert (outputs[7].track_ids.tolist() == outputs[-1].track_ids.tolist()) is kept
    assert len(outputs[8]) == 1 and outputs[8].detection_index.tolist() == [-1]


def test_output_rule_and_coasting_box_is_the_prediction():
    tracker = AB3DMOTTracker()
    box = np.array([10.0, 0, 0, 4, 2, 1.5, 0])
    step = np.array([1.0, 0, 0, 0, 0, 0, 0])
    sizes = [len(tracker.update(FrameDetections.from_boxes(box + k * step))) for k in range(6)]
    assert sizes == [1] * 6
    coast = tracker.update(FrameDetections.empty())
    assert coast.track_ids.tolist() == [1]
    # the filter has learnt ~1 m a frame: the coasting box lies ahead of the last detection
    assert coast.boxes_lidar[0, 0] > 10.0 + 5 + 0.5
    assert len(tracker.update(FrameDetections.empty())) == 0


def test_hits_are_total_not_consecutive_and_first_frames_shown():
    tracker = AB3DMOTTracker(min_hits=3)
    rng = np.random.default_rng(0)
    sizes = []
    for _ in range(5):
        box = np.r_[rng.uniform(0, 100, 2), 0, 4, 2, 1.5, 0]
        sizes.append(len(tracker.update(FrameDetections.from_boxes(box))))
    # frames 1-3 show everything (frame_count <= min_hits), later unconfirmed tracks are hidden
    assert sizes == [1, 2, 2, 0, 0]


def test_scaled_time_step_changes_little():
    # a unit-step constant-velocity filter just learns velocity per update: telling it the
    # step (dt=2) gives nearly the same predictions, which is why no "told-dt" variant is offered
    scn = moving_objects(20, [(5.0, 0.0, 0.0)], speeds=[1.2])
    boxes = scn.boxes[::2]
    coast = {}
    for dt in (1.0, 2.0):
        tracker = AB3DMOTTracker(frame_dt=dt)
        for b in boxes:
            out = tracker.update(FrameDetections.from_boxes(b))
        assert out.track_ids.tolist() == [1]
        coast[dt] = tracker.update(FrameDetections.empty()).boxes_lidar[0, 0]
    truth_next = boxes[-1][0, 0] + 2.4
    assert abs(coast[1.0] - truth_next) < 0.05 and abs(coast[2.0] - truth_next) < 0.05


def test_fast_object_is_lost_at_first_association():
    # zero initial velocity: 6 m a frame with a 4 m box never matches (AB3DMOT issue #47)
    scn = moving_objects(10, [(5.0, 0.0, 0.1)], speeds=[6.0])
    outputs = run(AB3DMOTTracker(), scn, flow="none")
    assert all(len(out) == 0 for out in outputs[3:])


def test_unwrapped_detection_heading_does_not_spin_the_filter():
    tracker = AB3DMOTTracker()
    box = np.array([10.0, 0, 0, 4, 2, 1.5, 0.2])
    for k in range(5):
        yaw = 0.2 + (2 * np.pi if k % 2 else 0.0) + (np.pi if k == 3 else 0.0)
        out = tracker.update(FrameDetections.from_boxes(box + [0, 0, 0, 0, 0, 0, yaw - 0.2]))
    # headings 0.2, 0.2 + 2pi, 0.2 + pi (flipped) are one orientation: the state stays at 0.2
    assert abs(float(out.boxes_lidar[0, 6]) - 0.2) < 1e-6 or \
        abs(abs(float(out.boxes_lidar[0, 6]) - 0.2) - np.pi) < 1e-6


def test_told_variant_steps_over_a_dropped_frame():
    # 1 m a frame; after frame 9 one frame is dropped: the told variant predicts 2 m ahead
    predictions = {}
    for told in (False, True):
        tracker = AB3DMOTTracker(told_frame_gap=told)
        box = np.array([10.0, 0, 0, 4, 2, 1.5, 0])
        for k in range(10):
            tracker.update(FrameDetections.from_boxes(box + [k, 0, 0, 0, 0, 0, 0]), frame_gap=1)
        coast = tracker.update(FrameDetections.empty(), frame_gap=2)
        predictions[told] = float(coast.boxes_lidar[0, 0])
    assert abs(predictions[True] - 21.0) < 0.05
    assert abs(predictions[False] - 20.0) < 0.05
