"""The per-object rigid refinement of the ego-compensated FlowNet3D: analytic scenes whose
true flow is known exactly (a street sampled twice, boxes moving rigidly), brute-force
scores, and the query path's rows equal to the whole cloud's."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.flow.odometry import cloud_columns
from flowmot.flow.refine import RefineSettings, RigidRefiner, azimuth_span, fit_score
from tests.flow.test_icp import _pose, _scene

pytest.importorskip("kiss_icp")


def _transform(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]


def test_fit_score_is_the_mean_clipped_distance_over_the_points_in_view():
    rng = np.random.default_rng(3)
    pc2 = rng.uniform(-5, 5, (400, 3)) + [20, 0, 0]
    moved = rng.uniform(-6, 6, (50, 3)) + [20, 0, 0]
    span = azimuth_span(pc2)
    brute = [min(1.0, np.linalg.norm(pc2 - p, axis=1).min()) for p in moved]
    inside = [span[0] <= np.arctan2(p[1], p[0]) <= span[1] for p in moved]
    got = fit_score(moved, cloud_columns(pc2), span, truncate=1.0, min_visible=0.5)
    assert np.isclose(got, np.mean(np.array(brute)[inside]))
    assert np.isclose(fit_score(moved, cloud_columns(pc2), None, 1.0, 0.5), np.mean(brute))
    # most points out of view: the fit cannot be scored
    assert fit_score(moved - [0, 30, 0], cloud_columns(pc2), span, 1.0, 0.5) == np.inf
    # a whole turn of directions: everything is in view
    ring = np.c_[np.cos(np.linspace(-np.pi, np.pi, 360)), np.sin(np.linspace(-np.pi, np.pi, 360)),
                 np.zeros(360)]
    assert azimuth_span(10 * ring) is None


def _refine_scene(box_motion, network_error):
    """A street, the ego 2 m forward, a box with ``box_motion`` in the world; the network's
    flow is exact on the street and off by ``network_error`` on the box."""
    ego = _pose(0.5, -2.0, 0.05)
    pc1, pc2, truth, box = _scene(ego, np.asarray(box_motion, float))
    p1 = pc1.astype(np.float64)
    warped = _transform(p1, ego)
    network = truth.astype(np.float64).copy()
    network[box] += network_error
    return p1, warped, pc2.astype(np.float64), ego, truth, box, network


@pytest.mark.parametrize("box_motion, network_error", [
    ([2.0, 0.0, 0.0], [-1.0, 0.2, 0.0]),   # drives with the ego: no motion in the sensor frame
    ([2.6, 0.3, 0.0], [0.5, -0.3, 0.0]),   # faster, changing lane
    ([-1.5, 0.0, 0.0], [0.6, 0.4, 0.0]),   # oncoming
])
def test_a_rigid_box_gets_its_true_flow_and_the_street_keeps_its_own(box_motion,
                                                                     network_error):
    p1, warped, pc2, ego, truth, box, network = _refine_scene(box_motion, network_error)
    refiner = RigidRefiner()
    flow = refiner.refine(p1, warped, pc2, ego, network, refiner.clusters(warped, None))
    err = np.linalg.norm(flow - truth, axis=1)
    assert np.linalg.norm(network - truth, axis=1)[box].mean() > 0.5
    assert err[box].mean() < 0.1  # 64 points of surfaces sampled anew each frame
    np.testing.assert_array_equal(flow[~box], network[~box])  # facades and poles untouched
    assert refiner.last_refined == 1


def test_a_good_network_flow_is_kept():
    p1, warped, pc2, ego, truth, box, network = _refine_scene([2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    refiner = RigidRefiner()
    flow = refiner.refine(p1, warped, pc2, ego, network, refiner.clusters(warped, None))
    np.testing.assert_array_equal(flow, network)


def _rail_at_the_view_edge(rng):
    """A rail of 1.5 m pieces every 2.3 m at y = -11 m, and the ego 2.3 m forward: both
    scans cropped to +-51.2 degrees, so the piece at the view's edge leaves the second
    scan's view when it stays put (the static truth), while the rail's period makes "no
    motion in the sensor frame" fit it perfectly."""
    def rail(shift):
        pieces = [np.c_[rng.uniform(s, s + 1.5, 300), rng.normal(-11, 0.02, 300),
                        rng.uniform(-1.2, -0.5, 300)] for s in np.arange(-20, 60, 2.3)]
        pts = np.concatenate(pieces) - [shift, 0, 0]
        return pts[np.abs(np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))) <= 51.2]

    ego = _pose(0.0, -2.3, 0.0)
    pc1, pc2 = rail(0.0), rail(2.3)
    warped = _transform(pc1, ego)
    return pc1, warped, pc2, ego, warped - pc1  # the network: exactly static


def test_at_the_view_edge_a_rail_stays_static_unless_the_network_says_it_moves():
    rng = np.random.default_rng(0)
    pc1, warped, pc2, ego, network = _rail_at_the_view_edge(rng)
    without_fresh = RefineSettings(min_fresh=0.0)
    refiner = RigidRefiner(without_fresh)
    clusters = refiner.clusters(warped, None)
    np.testing.assert_array_equal(refiner.refine(pc1, warped, pc2, ego, network, clusters),
                                  network)
    # the rule is what keeps it: without it the edge piece is sent with the sensor
    credulous = RigidRefiner(RefineSettings(min_fresh=0.0, network_agreement=-np.inf))
    moved = credulous.refine(pc1, warped, pc2, ego, network, clusters)
    assert credulous.last_refined >= 1
    assert np.abs(moved - network).max() > 1.0


def test_the_flownet3d_estimator_refines_a_car_driving_with_the_ego():
    """The shipped ego-compensated FlowNet3D: a box driving with the ego (true flow 0 in
    the sensor frame, residual 2 m after compensation); and its query rows are the whole
    cloud's."""
    from flowmot.flow.estimators import make_estimator, make_flownet3d

    pc1, pc2, truth, box = _scene(_pose(0.0, -2.0, 0.0), np.array([2.0, 0.0, 0.0]))
    refined = make_estimator("flownet3d", n_points=2048)
    full = refined.estimate(pc1, pc2)
    network = make_flownet3d(n_points=2048, refine=False).estimate(pc1, pc2)
    assert refined.refiner.last_refined >= 1
    assert np.linalg.norm(network - truth, axis=1)[box].mean() > 0.5
    assert np.linalg.norm(full - truth, axis=1)[box].mean() < 0.05
    np.testing.assert_allclose(full[~box], network[~box], atol=1e-5)  # the street as it was
    query = box.copy()
    query[::97] = True
    part = make_estimator("flownet3d", n_points=2048).estimate(pc1, pc2, query=query)
    np.testing.assert_allclose(part[query], full[query], atol=1e-5)
