"""LiDAR <-> camera box conversion and 2D image boxes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.boxes import box_corners, wrap_angle
from flowmot.kitti import (
    camera_boxes_to_lidar,
    default_calib,
    image_boxes,
    lidar_boxes_to_camera,
)
from tests.kitti.conftest import random_boxes_lidar, random_calib


def kitti_camera_corners(dims_hwl, location, rotation_y):
    """KITTI's corner formula (devkit definition): x = ±l/2, y in {0, -h}, z = ±w/2,
    rotated by Ry(ry) then translated by the location."""
    out = []
    for (h, w, l), loc, ry in zip(dims_hwl, location, rotation_y, strict=True):
        x = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * l / 2
        y = np.array([0, 0, 0, 0, -1, -1, -1, -1]) * h
        z = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * w / 2
        c, s = np.cos(ry), np.sin(ry)
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        out.append((rot @ np.stack([x, y, z])).T + loc)
    return np.array(out)


def sorted_rows(a):
    return a[np.lexsort(a.T[::-1])]


def test_default_rig_formulas():
    calib = default_calib()
    boxes = random_boxes_lidar(np.random.default_rng(1), 50)
    dims, loc, ry, alpha = lidar_boxes_to_camera(boxes, calib)
    np.testing.assert_allclose(dims, boxes[:, [5, 4, 3]])
    # bottom centre: camera y is -(LiDAR z) - 0.08, so bottom = centre y + h/2
    np.testing.assert_allclose(loc[:, 0], -boxes[:, 1], atol=1e-12)
    np.testing.assert_allclose(loc[:, 1], -(boxes[:, 2] - boxes[:, 5] / 2) - 0.08, atol=1e-12)
    np.testing.assert_allclose(loc[:, 2], boxes[:, 0] - 0.27, atol=1e-12)
    np.testing.assert_allclose(ry, wrap_angle(-boxes[:, 6] - np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(alpha, wrap_angle(ry - np.arctan2(loc[:, 0], loc[:, 2])), atol=1e-12)
    assert (ry >= -np.pi).all() and (ry < np.pi).all()
    assert (alpha >= -np.pi).all() and (alpha < np.pi).all()


def test_corners_agree_with_kitti_corner_formula():
    """Independent check: KITTI's camera-frame corner formula gives the same 8 points
    as flowmot.boxes.box_corners transformed into the camera frame."""
    calib = default_calib()
    boxes = random_boxes_lidar(np.random.default_rng(2), 30)
    dims, loc, ry, _ = lidar_boxes_to_camera(boxes, calib)
    ours = calib.lidar_to_cam(box_corners(boxes).reshape(-1, 3)).reshape(-1, 8, 3)
    theirs = kitti_camera_corners(dims, loc, ry)
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(
            sorted_rows(np.round(a, 9)), sorted_rows(np.round(b, 9)), atol=1e-8
        )


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), tilt=st.floats(0.0, 40.0))
def test_round_trip_general_calib(seed, tilt):
    rng = np.random.default_rng(seed)
    calib = random_calib(rng, tilt_deg=tilt)
    boxes = random_boxes_lidar(rng, 20)
    back = camera_boxes_to_lidar(*lidar_boxes_to_camera(boxes, calib)[:3], calib)
    np.testing.assert_allclose(back[:, :6], boxes[:, :6], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 6] - boxes[:, 6]), 0.0, atol=1e-9)


def test_rotation_y_follows_the_rotated_heading_under_tilt():
    """Under a general Tr_velo_cam, rotation_y is the azimuth (in the camera x-z plane)
    of the heading vector rotated into the camera frame."""
    rng = np.random.default_rng(5)
    calib = random_calib(rng, tilt_deg=20)
    boxes = random_boxes_lidar(rng, 40)
    _, _, ry, _ = lidar_boxes_to_camera(boxes, calib)
    front = boxes[:, :3] + np.stack([np.cos(boxes[:, 6]), np.sin(boxes[:, 6]), 0 * boxes[:, 6]], 1)
    heading_cam = calib.lidar_to_cam(front) - calib.lidar_to_cam(boxes[:, :3])
    # object x axis after Ry(ry) is (cos ry, 0, -sin ry): parallel to the heading's x-z part
    cross = np.cos(ry) * heading_cam[:, 2] + np.sin(ry) * heading_cam[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert (np.cos(ry) * heading_cam[:, 0] - np.sin(ry) * heading_cam[:, 2] > 0).all()


def test_empty_boxes():
    calib = default_calib()
    dims, loc, ry, alpha = lidar_boxes_to_camera(np.zeros((0, 7)), calib)
    assert dims.shape == (0, 3) and loc.shape == (0, 3) and ry.shape == (0,)
    assert camera_boxes_to_lidar(dims, loc, ry, calib).shape == (0, 7)
    bbox, visible = image_boxes(np.zeros((0, 7)), calib)
    assert bbox.shape == (0, 4) and visible.shape == (0,)


def test_image_boxes_inside_image_and_match_brute_force():
    calib = default_calib()
    rng = np.random.default_rng(7)
    boxes = random_boxes_lidar(rng, 300)
    boxes[:, 1] *= 3  # many outside the field of view
    bbox, visible = image_boxes(boxes, calib)
    w, h = calib.image_size
    assert visible.any() and (~visible).any()
    assert (bbox[:, [0, 2]] >= 0).all() and (bbox[:, [0, 2]] <= w - 1).all()
    assert (bbox[:, [1, 3]] >= 0).all() and (bbox[:, [1, 3]] <= h - 1).all()
    assert (bbox[visible, 2] > bbox[visible, 0]).all() and (
        bbox[visible, 3] > bbox[visible, 1]
    ).all()
    np.testing.assert_array_equal(bbox[~visible], 0.0)
    # brute force for boxes fully in front: project corners, clip
    corners = box_corners(boxes)
    depth = calib.image_depth(corners.reshape(-1, 3)).reshape(-1, 8)
    front = (depth > 0.1).all(axis=1)
    for k in np.flatnonzero(front & visible):
        uv = calib.project_to_image(corners[k])
        ref = [
            max(uv[:, 0].min(), 0),
            max(uv[:, 1].min(), 0),
            min(uv[:, 0].max(), w - 1),
            min(uv[:, 1].max(), h - 1),
        ]
        np.testing.assert_allclose(bbox[k], ref, atol=1e-9)
    # a box fully visible projects without clipping: the 2D box contains every corner
    # projection, so points of the box surface project inside it
    for k in np.flatnonzero(front & visible)[:20]:
        surface = rng.uniform(-0.5, 0.5, (100, 3)) * boxes[k, 3:6]
        c, s = np.cos(boxes[k, 6]), np.sin(boxes[k, 6])
        pts = surface @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + boxes[k, :3]
        uv = np.clip(calib.project_to_image(pts), 0, [w - 1, h - 1])
        assert (uv[:, 0] >= bbox[k, 0] - 1e-9).all() and (uv[:, 0] <= bbox[k, 2] + 1e-9).all()
        assert (uv[:, 1] >= bbox[k, 1] - 1e-9).all() and (uv[:, 1] <= bbox[k, 3] + 1e-9).all()


def test_boxes_behind_or_straddling_the_camera():
    calib = default_calib()
    boxes = np.array(
        [
            [-10.0, 0.0, -0.9, 4.0, 1.8, 1.5, 0.0],  # fully behind: not visible
            [0.5, 0.0, -0.9, 4.0, 1.8, 1.5, 0.0],  # straddles the camera plane
            [30.0, 0.0, -0.9, 4.0, 1.8, 1.5, 0.0],  # plain, ahead
            [3.0, 40.0, -0.9, 4.0, 1.8, 1.5, 0.0],  # ahead but far to the left: off image
        ]
    )
    bbox, visible = image_boxes(boxes, calib)
    np.testing.assert_array_equal(visible, [False, True, True, False])
    # the straddling box is seen from inside its front part: it covers most of the image
    assert bbox[1, 0] == 0 and bbox[1, 2] == 1241
    assert np.isfinite(bbox).all()
    # clipping in 3D: the straddling box's 2D box contains the cut polygon's projection,
    # which matches a brute-force dense sampling of the box's visible surface
    rng = np.random.default_rng(0)
    surface = rng.uniform(-0.5, 0.5, (20000, 3)) * boxes[1, 3:6] + boxes[1, :3]
    surface = surface[calib.image_depth(surface) > 0.1]
    uv = np.clip(calib.project_to_image(surface), 0, [1241, 374])
    assert uv[:, 1].min() >= bbox[1, 1] - 1e-6 and uv[:, 1].max() <= bbox[1, 3] + 1e-6


def test_image_size_argument():
    calib = default_calib()
    boxes = np.array([[8.0, 0.0, -0.9, 4.0, 1.8, 1.5, 0.3]])
    big, _ = image_boxes(boxes, calib)
    small, visible = image_boxes(boxes, calib, image_size=(620, 187))
    assert visible[0]
    assert small[0, 2] <= 619 and small[0, 3] <= 186
    assert small[0, 2] < big[0, 2]


def test_invalid_boxes_raise():
    with pytest.raises(Exception, match="degenerate"):
        lidar_boxes_to_camera(np.array([[1, 0, 0, 0, 1, 1, 0.0]]), default_calib())


def test_calib_without_a_defined_rotation_y_raises():
    calib = default_calib()
    # LiDAR z axis mapped onto camera z: the LiDAR x-y plane is edge-on to camera x-z
    calib.Tr_velo_cam = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])
    with pytest.raises(Exception, match="rotation_y is undefined"):
        lidar_boxes_to_camera(np.array([[5, 0, 0, 4, 2, 1.5, 0.0]]), calib)
