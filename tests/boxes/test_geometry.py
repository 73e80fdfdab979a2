"""Corners, yaw wrapping, rigid transforms and point-in-box tests."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.boxes import (
    as_boxes,
    bev_corners,
    box_corners,
    box_volume,
    points_in_boxes,
    transform_boxes,
    wrap_angle,
)
from flowmot.errors import InputError


def rotation_z(angle, translation=(0.0, 0.0, 0.0)):
    transform = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    transform[:2, :2] = [[c, -s], [s, c]]
    transform[:3, 3] = translation
    return transform


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_equivalence(angle):
    wrapped = wrap_angle(angle)
    assert -np.pi <= wrapped < np.pi
    assert np.cos(wrapped) == pytest.approx(np.cos(angle), abs=1e-9)
    assert np.sin(wrapped) == pytest.approx(np.sin(angle), abs=1e-9)


def test_wrap_angle_boundaries():
    assert wrap_angle(np.pi) == -np.pi
    assert wrap_angle(-np.pi) == -np.pi
    np.testing.assert_allclose(wrap_angle(np.array([3 * np.pi / 2, 0.5])), [-np.pi / 2, 0.5])


def test_corner_order_and_heading():
    box = np.array([[10, 5, 1, 4, 2, 1.5, np.pi / 2]])  # heading along +y
    corners = box_corners(box)[0]
    # front-left-bottom: 2 m along +y (heading), 1 m to the left (-x).
    np.testing.assert_allclose(corners[0], [9, 7, 0.25], atol=1e-12)
    np.testing.assert_allclose(corners[2], [11, 3, 0.25], atol=1e-12)
    np.testing.assert_allclose(corners[4], [9, 7, 1.75], atol=1e-12)
    quad = bev_corners(box)[0]
    signed_area = 0.5 * np.sum(
        quad[:, 0] * np.roll(quad[:, 1], -1) - np.roll(quad[:, 0], -1) * quad[:, 1]
    )
    assert signed_area == pytest.approx(8.0)  # counter-clockwise, l * w
    assert box_volume(box)[0] == pytest.approx(12.0)


@settings(deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-100, 100), st.floats(-100, 100), st.floats(-3, 3))
def test_transform_moves_corners_rigidly(angle, tx, ty, tz):
    rng = np.random.default_rng(0)
    boxes = np.column_stack(
        [rng.uniform(-20, 20, (5, 3)), rng.uniform(0.5, 5, (5, 3)), rng.uniform(-np.pi, np.pi, 5)]
    )
    transform = rotation_z(angle, (tx, ty, tz))
    moved = transform_boxes(boxes, transform)
    expected = box_corners(boxes) @ transform[:3, :3].T + transform[:3, 3]
    got = box_corners(moved)
    # Same corner set (the order is fixed by the heading, so equal up to rounding).
    np.testing.assert_allclose(got, expected, atol=1e-8)
    assert np.all((moved[:, 6] >= -np.pi) & (moved[:, 6] < np.pi))


def test_transform_inverse_round_trip():
    boxes = np.array([[3, -2, 0.5, 4, 1.8, 1.5, 2.9], [-7, 1, 0.2, 0.8, 0.6, 1.7, -3.0]])
    transform = rotation_z(0.7, (100.0, -50.0, 1.0))
    back = transform_boxes(transform_boxes(boxes, transform), np.linalg.inv(transform))
    np.testing.assert_allclose(back, boxes, atol=1e-9)


def test_points_in_boxes_against_brute_force():
    rng = np.random.default_rng(5)
    boxes = np.column_stack(
        [
            rng.uniform(-10, 10, (8, 2)),
            rng.uniform(-1, 1, 8),
            rng.uniform(1, 5, (8, 3)),
            rng.uniform(-np.pi, np.pi, 8),
        ]
    )
    points = rng.uniform(-12, 12, (5000, 3))
    points[:, 2] = rng.uniform(-3, 3, 5000)
    got = points_in_boxes(points, boxes)
    expected = np.full(len(points), -1)
    for index in range(len(boxes) - 1, -1, -1):  # lowest index wins
        x, y, z, l, w, h, yaw = boxes[index]
        d = points - [x, y, z]
        local_x = np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1]
        local_y = -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]
        inside = (abs(local_x) <= l / 2) & (abs(local_y) <= w / 2) & (abs(d[:, 2]) <= h / 2)
        expected[inside] = index
    np.testing.assert_array_equal(got, expected)
    assert (got >= 0).sum() > 100


def test_points_in_boxes_empty():
    box = np.array([[0, 0, 0, 1, 1, 1, 0.0]])
    assert points_in_boxes(np.zeros((0, 3)), box).shape == (0,)
    assert (points_in_boxes(np.ones((4, 3)), np.zeros((0, 7))) == -1).all()


def test_as_boxes_errors():
    with pytest.raises(InputError, match="expected an"):
        as_boxes(np.zeros((3, 6)))
    with pytest.raises(InputError, match="degenerate"):
        as_boxes(np.array([[0, 0, 0, 1, 0, 1, 0]]))
    with pytest.raises(InputError, match="non-finite"):
        as_boxes(np.array([[0, 0, np.inf, 1, 1, 1, 0]]))
    assert as_boxes(np.array([0, 0, 0, 1, 1, 1, 0])).shape == (1, 7)


def test_rotation_z_turns_x_onto_y_and_is_orthonormal():
    from flowmot.boxes import rotation_z as rotation_3x3

    np.testing.assert_allclose(rotation_3x3(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    r = rotation_3x3(0.3)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0) and r[2, 2] == 1.0
