"""Bad input never stops either tracker and never yields a NaN box."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.track import AB3DMOTTracker, FlowMOTTracker, FrameDetections
from tests.track.scenarios import moving_objects

TRACKERS = [FlowMOTTracker, AB3DMOTTracker]


def _finite(out):
    return np.isfinite(out.boxes_lidar).all() and np.isfinite(out.scores).all()


@pytest.mark.parametrize("make", TRACKERS)
def test_nan_and_degenerate_detections_are_dropped(make):
    tracker = make()
    good = [10.0, 0, 0, 4, 2, 1.5, 0]
    boxes = np.array([good, [np.nan, 0, 0, 4, 2, 1.5, 0], [20.0, 0, 0, 0.0, 2, 1.5, 0],
                      [30.0, 0, 0, 4, 2, 1.5, np.inf]])
    dets = FrameDetections.from_boxes(boxes, scores=[0.9, 0.8, 0.7, 0.6],
                                      bbox_2d=np.full((4, 4), np.nan), alpha=[np.nan] * 4)
    for _ in range(4):
        out = tracker.update(dets)
        assert len(out) == 1 and out.detection_index.tolist() == [0] and _finite(out)
        assert (out.bbox_2d == -1).all() and (out.alpha == -10).all()
    nan_score = FrameDetections.from_boxes(np.array([good]), scores=[np.nan])
    assert _finite(tracker.update(nan_score))


@pytest.mark.parametrize("make", TRACKERS)
def test_frames_without_detections_or_points(make):
    scn = moving_objects(12, [(10.0, 0.0, 0.0)], speeds=[1.0])
    tracker = make()
    ids = []
    for f in range(12):
        dets = FrameDetections.empty() if f == 6 else FrameDetections.from_boxes(scn.boxes[f])
        points = np.zeros((0, 3)) if f in (4, 5) else (None if f == 8 else scn.points[f])
        out = tracker.update(dets, points=points)
        assert _finite(out)
        ids.append(out.track_ids.tolist())
    assert ids[3:] == [[1]] * 9  # one missed detection and missing clouds keep the id


@pytest.mark.parametrize("make", TRACKERS)
def test_one_frame_sequence_outputs_the_detections(make):
    dets = FrameDetections.from_boxes(np.array([[10.0, 0, 0, 4, 2, 1.5, 0],
                                                [20.0, 3, 0, 4, 2, 1.5, 1.0]]))
    out = make().update(dets, points=np.zeros((0, 3)))
    assert sorted(out.track_ids.tolist()) == [1, 2] and _finite(out)


def test_detections_far_outside_the_cloud_use_the_fallback():
    rng = np.random.default_rng(0)
    far = np.array([[5000.0, -3000.0, 40.0, 4, 2, 1.5, 0.2]])
    tracker = FlowMOTTracker()
    for k in range(5):
        points = rng.uniform(-50, 50, (300, 3))
        flow = None if k == 0 else np.full((300, 3), 0.5)
        out = tracker.update(FrameDetections.from_boxes(far + [k * 0.5, 0, 0, 0, 0, 0, 0]),
                             points=points, flow=flow)
        assert _finite(out)
    assert out.track_ids.tolist() == [1]
    assert tracker.flow_predictions == 0


def test_nan_points_and_flow_are_ignored():
    scn = moving_objects(6, [(10.0, 0.0, 0.0)], speeds=[1.0])
    tracker = FlowMOTTracker()
    for f in range(6):
        points = scn.points[f].copy()
        points[::7] = np.nan
        flow = None
        if f:
            flow = np.tile([1.0, 0.0, 0.0], (len(scn.points[f - 1]), 1))
            flow[::5] = np.nan
        out = tracker.update(FrameDetections.from_boxes(scn.boxes[f]), points=points, flow=flow)
        assert _finite(out)
    assert out.track_ids.tolist() == [1] and tracker.flow_predictions > 0


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_random_streams_keep_the_output_invariants(seed):
    """Random births, deaths, jitter, misses, NaN rows: ids unique, boxes finite, rows mapped."""
    rng = np.random.default_rng(seed)
    trackers = [FlowMOTTracker(), AB3DMOTTracker()]
    objects = rng.uniform([0, -20, -np.pi], [60, 20, np.pi], (6, 3))
    for f in range(15):
        objects[:, :2] += rng.normal(0, 1.0, (6, 2))
        shown = objects[rng.random(6) < 0.8]
        boxes = np.c_[shown[:, :2], np.zeros(len(shown)), np.tile([4, 1.8, 1.5], (len(shown), 1)),
                      shown[:, 2]]
        if f % 5 == 2 and len(boxes):
            boxes[0, 0] = np.nan
        dets = FrameDetections.from_boxes(boxes, scores=rng.random(len(boxes)))
        points = rng.uniform(-5, 60, (200, 3)) if f % 4 else None
        flow = rng.normal(0, 1, (200, 3)) if f % 4 and (f - 1) % 4 else None
        for tracker in trackers:
            out = tracker.update(dets, points=points, flow=flow)
            assert len(set(out.track_ids.tolist())) == len(out) and _finite(out)
            matched = out.detection_index >= 0
            assert (out.detection_index < len(dets)).all()
            assert np.isfinite(dets.boxes_lidar[out.detection_index[matched]]).all()
            if isinstance(tracker, FlowMOTTracker):  # matched tracklets carry the detection's box
                np.testing.assert_array_equal(out.boxes_lidar[matched],
                                              dets.boxes_lidar[out.detection_index[matched]])
