"""The box-based oracle estimator: exact rigid flow for boxes, ego motion elsewhere."""

import numpy as np

from flowmot.flow.oracle import BoxOracleFlow, ego_motion
from tests.track.scenarios import sample_in_boxes


def _local(points, box):
    c, s = np.cos(box[6]), np.sin(box[6])
    d = points - box[:3]
    return np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]]


def test_points_move_rigidly_with_their_box_and_background_with_ego():
    rng = np.random.default_rng(0)
    box_t = np.array([[10.0, 2.0, 0.5, 4.0, 1.8, 1.5, 0.3]])
    box_t1 = np.array([[13.0, 3.5, 0.6, 4.0, 1.8, 1.5, 0.5]])
    yaw = 0.1
    world_t = np.eye(4)
    world_t1 = np.eye(4)
    world_t1[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    world_t1[:3, 3] = [1.5, 0.2, 0.0]
    t1_from_t = ego_motion(world_t, world_t1)
    obj = sample_in_boxes(box_t, 50, rng)
    background = np.c_[rng.uniform(-30, -5, (30, 2)), rng.uniform(0, 2, 30)]
    points = np.concatenate([obj, background])
    flow = BoxOracleFlow(box_t, [7], box_t1, [7], t1_from_t).estimate(points, points)
    moved = points + flow
    np.testing.assert_allclose(_local(moved[:50], box_t1[0]), _local(obj, box_t[0]), atol=1e-5)
    expected_bg = background @ t1_from_t[:3, :3].T + t1_from_t[:3, 3]
    np.testing.assert_allclose(moved[50:], expected_bg, atol=1e-5)
    assert flow.dtype == np.float32 and flow.shape == points.shape


def test_object_missing_in_second_frame_is_treated_as_static():
    box_t = np.array([[10.0, 2.0, 0.5, 4.0, 1.8, 1.5, 0.3]])
    points = np.array([[10.0, 2.0, 0.5]])
    flow = BoxOracleFlow(box_t, [1], np.zeros((0, 7)), [], None).estimate(points, points)
    np.testing.assert_allclose(flow, 0.0)


def test_overlapping_boxes_assign_points_as_points_in_boxes_does():
    """The bucketed assignment picks the same box per point as the dense
    ``points_in_boxes`` (lowest index wins where grown boxes overlap)."""
    from flowmot.boxes import points_in_boxes

    rng = np.random.default_rng(3)
    n = 40
    boxes_t = np.c_[rng.uniform(-30, 30, (n, 2)), rng.uniform(-1, 1, n),
                    rng.uniform(1, 6, (n, 3)), rng.uniform(-np.pi, np.pi, n)]
    boxes_t[:5, :3] = boxes_t[5:10, :3] + 0.5  # some boxes overlap
    boxes_t1 = boxes_t.copy()
    boxes_t1[:, :2] += rng.normal(size=(n, 2))
    boxes_t1[:, 6] += rng.normal(scale=0.2, size=n)
    ids = np.arange(n) + 100
    points = np.concatenate([sample_in_boxes(boxes_t, 30, rng),
                             np.c_[rng.uniform(-35, 35, (2000, 2)), rng.uniform(-2, 3, 2000)]])
    oracle = BoxOracleFlow(boxes_t, ids, boxes_t1, ids, margin=0.1)
    flow = oracle.estimate(points, points)
    owner = points_in_boxes(points, oracle._grown_t)
    expected = np.zeros_like(points)
    inside = owner >= 0
    m = oracle._motions[owner[inside]]
    expected[inside] = np.einsum("nij,nj->ni", m[:, :3, :3], points[inside]) + m[:, :3, 3] \
        - points[inside]
    assert inside.sum() > 1000 and len(np.unique(owner[inside])) == n
    np.testing.assert_array_equal(flow, expected.astype(np.float32))
