"""FlowMOT tracker: perfect detections, gaps, flow-driven prediction, output rule."""

import numpy as np
import pytest

from flowmot.boxes import wrap_angle
from flowmot.errors import InputError
from flowmot.track import FlowMOTTracker, FrameDetections
from tests.track.scenarios import gt_to_track, id_switches, moving_objects, run

STARTS = [(10.0, 0.0, 0.0), (20.0, 6.0, np.pi / 2), (15.0, -8.0, -2.5), (30.0, 3.0, 2.0)]


@pytest.mark.parametrize("flow", ["oracle", "zero", "none"])
@pytest.mark.parametrize("turning", [False, True])
def test_perfect_detections_zero_switches_tracked_after_min_det(flow, turning):
    rates = [0.08, -0.1, 0.05, 0.12] if turning else None
    scn = moving_objects(25, STARTS, speeds=[1.5, 1.0, 0.8, 2.0], yaw_rates=rates)
    outputs = run(FlowMOTTracker(), scn, flow=flow)
    mapping = gt_to_track(scn, outputs)
    assert id_switches(mapping) == 0
    for f, frame_map in enumerate(mapping):
        assert set(frame_map) == set(range(len(STARTS))), f"frame {f}: {frame_map}"
    assert len({t for m in mapping for t in m.values()}) == len(STARTS)
    # matched tracklets take the detection's box exactly
    for f, out in enumerate(outputs):
        expected = scn.boxes[f][out.detection_index]
        np.testing.assert_allclose(out.boxes_lidar[:, :6], expected[:, :6])
        np.testing.assert_allclose(out.boxes_lidar[:, 6], wrap_angle(expected[:, 6]))


def test_new_object_output_from_its_min_det_th_frame():
    scn = moving_objects(12, [(10.0, 0.0, 0.0), (30.0, 5.0, 0.0)], speeds=[1.0, 1.0])
    # object 1 first detected at frame 5
    outputs = run(FlowMOTTracker(), scn, drop={f: {1} for f in range(5)})
    first = [f for f, out in enumerate(outputs) if len(out) == 2]
    assert first[0] == 5 + 3 - 1
    assert all(len(outputs[f]) == 2 for f in range(7, 12))


def test_output_rule_first_min_det_frames_show_tentatives():
    tracker = FlowMOTTracker(min_det=3)
    rng = np.random.default_rng(1)
    sizes = []
    for _ in range(6):  # a fresh, never-repeated detection each frame: always tentative
        box = np.r_[rng.uniform(0, 100, 2), 0.0, 4.0, 1.8, 1.5, 0.0]
        sizes.append(len(tracker.update(FrameDetections.from_boxes(box))))
    assert sizes == [1, 1, 1, 0, 0, 0]


@pytest.mark.parametrize("gap, kept", [(1, True), (2, True), (3, False)])
def test_gaps_up_to_max_mis_keep_the_id(gap, kept):
    scn = moving_objects(20, [(10.0, 0.0, 0.3)], speeds=[1.5], yaw_rates=[0.03])
    drop = {f: {0} for f in range(8, 8 + gap)}
    outputs = run(FlowMOTTracker(max_mis=2), scn, flow="oracle", drop=drop)
    before = outputs[7].track_ids.tolist()
    after = outputs[-1].track_ids.tolist()
    assert len(before) == 1 and len(after) == 1
    assert (before == after) is kept
    for f in range(8, 8 + min(gap, 2)):  # coasting frames are output with a propagated box
        assert outputs[f].track_ids.tolist() == before
        assert outputs[f].detection_index.tolist() == [-1]
        # oracle flow carries the box along: it stays on the true box
        assert np.abs(outputs[f].boxes_lidar[0, :2] - scn.boxes[f][0, :2]).max() < 0.2


def test_fast_object_flow_keeps_id_zero_motion_loses_it():
    # 6 m a frame with a 4 m box: consecutive boxes never overlap
    scn = moving_objects(15, [(5.0, 0.0, 0.1)], speeds=[6.0])
    from flowmot.boxes import iou3d

    assert all(iou3d(scn.boxes[f], scn.boxes[f + 1])[0, 0] == 0 for f in range(14))
    with_flow = gt_to_track(scn, run(FlowMOTTracker(), scn, flow="oracle"))
    assert all(0 in m for m in with_flow) and id_switches(with_flow) == 0
    zero = run(FlowMOTTracker(), scn, flow="zero")
    zero_map = gt_to_track(scn, zero)
    assert all(len(out) == 0 for out in zero[3:])  # never confirmed after the first frames
    assert len({m[0] for m in zero_map if 0 in m}) == 3  # a new id every frame it shows


def test_fallback_uses_last_offset_when_box_is_empty():
    # two frames with flow, then no points: the tracklet keeps moving by its last offset
    scn = moving_objects(12, [(10.0, 0.0, 0.0)], speeds=[1.0])
    tracker = FlowMOTTracker()
    drop = {f: {0} for f in (9, 10)}
    outputs = run(tracker, scn, flow="none", drop=drop)
    for f in (9, 10):
        np.testing.assert_allclose(outputs[f].boxes_lidar[0, :3], scn.boxes[f][0, :3], atol=1e-9)
    assert tracker.flow_predictions == 0 and tracker.fallback_predictions > 0


def test_flow_of_wrong_length_is_an_input_error():
    tracker = FlowMOTTracker()
    dets = FrameDetections.from_boxes(np.array([10.0, 0, 0, 4, 2, 1.5, 0]))
    tracker.update(dets, points=np.zeros((5, 3)))
    with pytest.raises(InputError, match="flow"):
        tracker.update(dets, points=np.zeros((5, 3)), flow=np.zeros((4, 3)))


def test_reset_restarts_ids_and_frame_count():
    tracker = FlowMOTTracker()
    dets = FrameDetections.from_boxes(np.array([10.0, 0, 0, 4, 2, 1.5, 0]))
    for _ in range(4):
        tracker.update(dets)
    tracker.reset()
    out = tracker.update(dets)
    assert out.track_ids.tolist() == [1]
