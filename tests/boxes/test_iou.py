"""IoU / GIoU against an independent per-pair shapely reference, plus edge cases."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from flowmot.boxes import bev_corners, bev_iou, giou3d, iou3d, transform_boxes
from flowmot.errors import InputError


def random_boxes(rng, n, spread=5.0):
    boxes = np.zeros((n, 7))
    boxes[:, :2] = rng.uniform(-spread, spread, (n, 2))
    boxes[:, 2] = rng.uniform(-1, 1, n)
    boxes[:, 3:6] = rng.uniform(0.2, 5.0, (n, 3))
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return boxes


def shapely_reference(a, b):
    """Per-pair IoU, BEV IoU and GIoU with shapely polygons (the reference)."""
    iou = np.zeros((len(a), len(b)))
    bev = np.zeros_like(iou)
    giou = np.zeros_like(iou)
    corners_a, corners_b = bev_corners(a), bev_corners(b)
    for i, box_a in enumerate(a):
        for j, box_b in enumerate(b):
            poly_a, poly_b = Polygon(corners_a[i]), Polygon(corners_b[j])
            inter_area = poly_a.intersection(poly_b).area
            bev[i, j] = inter_area / (poly_a.area + poly_b.area - inter_area)
            low = max(box_a[2] - box_a[5] / 2, box_b[2] - box_b[5] / 2)
            high = min(box_a[2] + box_a[5] / 2, box_b[2] + box_b[5] / 2)
            inter = inter_area * max(0.0, high - low)
            union = np.prod(box_a[3:6]) + np.prod(box_b[3:6]) - inter
            iou[i, j] = inter / union
            height = max(box_a[2] + box_a[5] / 2, box_b[2] + box_b[5] / 2) - min(
                box_a[2] - box_a[5] / 2, box_b[2] - box_b[5] / 2
            )
            enclosing = poly_a.union(poly_b).convex_hull.area * height
            giou[i, j] = iou[i, j] - (enclosing - union) / enclosing
    return iou, bev, giou


@pytest.mark.parametrize("spread", [1.0, 5.0])
def test_matches_shapely_on_thousands_of_random_pairs(spread):
    rng = np.random.default_rng(int(spread * 10))
    a, b = random_boxes(rng, 50, spread), random_boxes(rng, 60, spread)
    ref_iou, ref_bev, ref_giou = shapely_reference(a, b)
    np.testing.assert_allclose(iou3d(a, b), ref_iou, atol=1e-9)
    np.testing.assert_allclose(bev_iou(a, b), ref_bev, atol=1e-9)
    np.testing.assert_allclose(giou3d(a, b), ref_giou, atol=1e-9)


def test_axis_aligned_boxes_sharing_edges_and_corners():
    # Grid-aligned boxes: touching edges, shared corners, collinear edges.
    a = np.array([[0, 0, 0, 2, 2, 1, 0], [0, 0, 0, 4, 2, 1, 0]], float)
    b = np.array([[2, 0, 0, 2, 2, 1, 0], [1, 1, 0, 2, 2, 1, 0], [0, 0, 0, 2, 4, 1, 0]], float)
    ref_iou, ref_bev, ref_giou = shapely_reference(a, b)
    np.testing.assert_allclose(iou3d(a, b), ref_iou, atol=1e-12)
    np.testing.assert_allclose(bev_iou(a, b), ref_bev, atol=1e-12)
    np.testing.assert_allclose(giou3d(a, b), ref_giou, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.25, 0.5, 1.0]),
                          st.sampled_from([0.0, 0.25, 0.5]),
                          st.sampled_from([0.5, 0.75, 1.0, 2.0]),
                          st.sampled_from([0.5, 0.75, 1.0]),
                          st.sampled_from([0.0, 2.2e-16, -2.2e-16, 1e-12, np.pi / 2,
                                           np.pi / 2 + 4.4e-16, np.pi])),
                min_size=2, max_size=2))
def test_giou_of_boxes_on_each_others_edges_within_rounding(boxes):
    # Corners a rounding error off the other box's edges (yaw 2e-16, pi/2): the hull's
    # march must not pass over its start (it gave GIoU 0.258 for a box inside another).
    a, b = (np.array([[x, y, 0.0, length, width, 1.0, yaw]]) for x, y, length, width, yaw
            in boxes)
    _, _, ref_giou = shapely_reference(a, b)
    np.testing.assert_allclose(giou3d(a, b), ref_giou, atol=1e-9)


def test_identical_boxes_give_exactly_one():
    rng = np.random.default_rng(1)
    boxes = random_boxes(rng, 200)
    assert (np.diag(iou3d(boxes, boxes)) == 1.0).all()
    assert (np.diag(bev_iou(boxes, boxes)) == 1.0).all()
    assert (np.diag(giou3d(boxes, boxes)) == 1.0).all()


def test_contained_box():
    outer = np.array([[0, 0, 0, 4, 4, 4, 0.3]])
    inner = np.array([[0.1, -0.2, 0.1, 1, 1, 1, 1.1]])
    assert iou3d(outer, inner)[0, 0] == pytest.approx(1 / 64, abs=1e-12)
    assert giou3d(outer, inner)[0, 0] == pytest.approx(1 / 64, abs=1e-12)


def test_disjoint_and_z_disjoint():
    a = np.array([[0, 0, 0, 2, 2, 2, 0]])
    far = np.array([[10, 0, 0, 2, 2, 2, 0.7]])
    above = np.array([[0, 0, 5, 2, 2, 2, 0]])
    assert iou3d(a, far)[0, 0] == 0.0
    assert iou3d(a, above)[0, 0] == 0.0
    assert bev_iou(a, above)[0, 0] == 1.0
    # GIoU of z-disjoint stacked boxes: C = 4 m² x 7 m (z from -1 to 6), U = 16.
    assert giou3d(a, above)[0, 0] == pytest.approx(-(28 - 16) / 28)


def test_rotated_by_pi_is_the_same_box():
    box = np.array([[1, 2, 0, 4, 2, 1.5, 0.4]])
    flipped = box.copy()
    flipped[0, 6] += np.pi
    assert iou3d(box, flipped)[0, 0] == pytest.approx(1.0, abs=1e-12)
    assert giou3d(box, flipped)[0, 0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_tiny_and_huge_boxes(scale):
    a = np.array([[0, 0, 0, 2, 1, 1, 0.2]]) * scale
    b = np.array([[0.5, 0.2, 0.1, 2, 1, 1, -0.3]]) * scale
    a[0, 6], b[0, 6] = 0.2, -0.3
    ref_iou, _, ref_giou = shapely_reference(a, b)
    np.testing.assert_allclose(iou3d(a, b), ref_iou, rtol=1e-7)
    np.testing.assert_allclose(giou3d(a, b), ref_giou, rtol=1e-7)


def test_far_from_origin_boxes():
    a = np.array([[9000.0, -30.0, 0, 4, 2, 1.5, 0.1]])
    b = a + np.array([[0.5, 0.3, 0, 0, 0, 0, 0.2]])
    ref_iou, _, _ = shapely_reference(a, b)
    np.testing.assert_allclose(iou3d(a, b), ref_iou, atol=1e-7)


def test_empty_inputs_give_empty_matrices():
    boxes = np.array([[0, 0, 0, 1, 1, 1, 0.0]])
    assert iou3d(np.zeros((0, 7)), boxes).shape == (0, 1)
    assert giou3d(boxes, np.zeros((0, 7))).shape == (1, 0)


@pytest.mark.parametrize(
    "bad", [[0, 0, 0, 0, 1, 1, 0], [0, 0, 0, 1, -1, 1, 0], [np.nan, 0, 0, 1, 1, 1, 0]]
)
def test_degenerate_or_nan_box_is_a_clear_error(bad):
    with pytest.raises(InputError, match=r"boxes_a\[0\]"):
        iou3d(np.array([bad], float), np.array([[0, 0, 0, 1, 1, 1, 0.0]]))


box_strategy = st.tuples(
    st.floats(-4, 4), st.floats(-4, 4), st.floats(-1, 1),
    st.floats(0.3, 4), st.floats(0.3, 4), st.floats(0.3, 3), st.floats(-np.pi, np.pi),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(box_strategy, min_size=1, max_size=4), st.lists(box_strategy, min_size=1,
       max_size=4), st.floats(-np.pi, np.pi), st.floats(-50, 50), st.floats(-50, 50))
# a 1e-6 rad turn moved 22 m away once fell within tolerances that scaled with the position
@example([(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0)], [(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1e-6)], 0.0,
         0.0, 22.0)
def test_properties_symmetry_range_rigid_invariance(list_a, list_b, angle, tx, ty):
    a, b = np.array(list_a), np.array(list_b)
    iou = iou3d(a, b)
    giou = giou3d(a, b)
    assert np.all((iou >= 0) & (iou <= 1)) and not np.isnan(iou).any()
    assert np.all((giou >= -1) & (giou <= iou + 1e-12))
    np.testing.assert_allclose(iou, iou3d(b, a).T, atol=1e-12)
    np.testing.assert_allclose(giou, giou3d(b, a).T, atol=1e-12)
    transform = np.eye(4)
    transform[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    transform[:3, 3] = [tx, ty, 0.5]
    moved_a, moved_b = transform_boxes(a, transform), transform_boxes(b, transform)
    np.testing.assert_allclose(iou3d(moved_a, moved_b), iou, atol=1e-9)
    np.testing.assert_allclose(giou3d(moved_a, moved_b), giou, atol=1e-9)
