"""Instance-prediction helpers and the shared Hungarian association."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.track import assign, associate
from flowmot.track.motion import (
    half_turn_difference,
    mean_flow_in_boxes,
    points_in_each_box,
    yaw_rate,
)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 6))
def test_points_in_each_box_equals_brute_force_per_box(seed, n_boxes):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (400, 3))
    boxes = np.c_[rng.uniform(-8, 8, (n_boxes, 3)), rng.uniform(0.5, 6, (n_boxes, 3)),
                  rng.uniform(-np.pi, np.pi, n_boxes)]
    got = points_in_each_box(points, boxes)
    assert len(got) == n_boxes
    for i, (x, y, z, length, width, height, yaw) in enumerate(boxes):  # brute force
        d = points - [x, y, z]
        local_x = np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1]
        local_y = -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]
        expected = np.flatnonzero((abs(local_x) <= length / 2) & (abs(local_y) <= width / 2)
                                  & (abs(d[:, 2]) <= height / 2))
        np.testing.assert_array_equal(got[i], expected)


def test_mean_flow_in_boxes_averages_inside_points_only():
    points = np.array([[0.0, 0, 0], [0.5, 0.2, 0], [5, 5, 0], [np.nan, 0, 0]])
    flow = np.array([[1.0, 0, 0], [3.0, 2, 0], [100, 100, 100], [9, 9, 9]])
    boxes = np.array([[0.0, 0, 0, 2, 2, 2, 0.3], [50.0, 0, 0, 1, 1, 1, 0]])
    mean, counts = mean_flow_in_boxes(points, flow, boxes)
    np.testing.assert_allclose(mean, [[2.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    assert counts.tolist() == [2, 0]


def test_half_turn_difference_ignores_flips():
    assert abs(half_turn_difference(0.1, 0.0) - 0.1) < 1e-12
    assert abs(half_turn_difference(np.pi + 0.1, 0.0) - 0.1) < 1e-12
    assert abs(half_turn_difference(-np.pi + 0.05, np.pi - 0.05) - 0.1) < 1e-12


def test_yaw_rate_over_gaps_and_flips():
    assert yaw_rate(np.array([1]), np.array([0.3])) == 0.0
    assert abs(yaw_rate(np.array([1, 2, 3]), np.array([0.0, 0.1, 0.2])) - 0.1) < 1e-12
    # a gap of two frames halves the per-frame rate; a pi flip in the middle changes nothing
    assert abs(yaw_rate(np.array([1, 3, 5]), np.array([0.0, 0.2 + np.pi, 0.4])) - 0.1) < 1e-12


def test_assign_rejects_pairs_below_threshold():
    iou = np.array([[0.9, 0.0], [0.0, 0.005]])
    result = assign(iou, 0.01)
    assert result.matches.tolist() == [[0, 0]]
    assert result.unmatched_tracks.tolist() == [1]
    assert result.unmatched_detections.tolist() == [1]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 4), st.integers(0, 4))
def test_assign_is_optimal_against_brute_force(seed, n_tracks, n_dets):
    iou = np.random.default_rng(seed).random((n_tracks, n_dets))
    result = assign(iou, 0.0)
    best = 0.0
    k = min(n_tracks, n_dets)
    for rows in itertools.permutations(range(n_tracks), k):
        for cols in itertools.permutations(range(n_dets), k):
            best = max(best, float(iou[list(rows), list(cols)].sum()))
    got = float(iou[result.matches[:, 0], result.matches[:, 1]].sum()) if k else 0.0
    assert abs(got - best) < 1e-9
    assert len(result.matches) + len(result.unmatched_tracks) == n_tracks
    assert len(result.matches) + len(result.unmatched_detections) == n_dets


def test_associate_matches_shuffled_boxes_and_handles_empty_sides():
    boxes = np.array([[0.0, 0, 0, 4, 2, 1.5, 0], [10.0, 0, 0, 4, 2, 1.5, 0.5],
                      [20.0, 5, 0, 4, 2, 1.5, -1]])
    result = associate(boxes + [0.3, 0, 0, 0, 0, 0, 0], boxes[[2, 0, 1]])
    assert sorted(result.matches.tolist()) == [[0, 1], [1, 2], [2, 0]]
    empty = associate(np.zeros((0, 7)), boxes)
    assert empty.matches.shape == (0, 2) and empty.unmatched_detections.tolist() == [0, 1, 2]
    assert associate(boxes, np.zeros((0, 7))).unmatched_tracks.tolist() == [0, 1, 2]
