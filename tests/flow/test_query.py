"""Flow where it is read: an estimator's answer to a query equals its whole-cloud flow on
the queried rows, and FlowMOT's mean box flow through the online loop's query path
equals the whole-cloud one."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.flow.estimators import make_estimator
from flowmot.online import EstimatorFlow, Frame, OnlineLoop, as_given
from flowmot.track import TRACKERS, FrameDetections
from flowmot.track.motion import mean_flow_in_boxes
from tests.flow.test_icp import _box, _pose, _scene, _world

pytest.importorskip("kiss_icp")
pytest.importorskip("sklearn")


@pytest.mark.parametrize("name", ["icp", "flownet3d", "nn", "zero"])
def test_a_query_gets_the_whole_cloud_flow_of_its_rows(name):
    pc1, pc2, _, box = _scene(_pose(1.0, -1.0, 0.0), np.array([2.0, 0.3, 0.0]))
    query = box.copy()
    query[::50] = True  # a few static points too
    options = {"n_points": 1024} if name == "flownet3d" else {}
    full = make_estimator(name, **options).estimate(pc1, pc2)
    part = make_estimator(name, **options).estimate(pc1, pc2, query=query)
    np.testing.assert_allclose(part[query], full[query], atol=1e-5)
    assert np.isnan(part[~query]).all()
    by_index = make_estimator(name, **options).estimate(pc1, pc2, query=np.flatnonzero(query))
    np.testing.assert_array_equal(by_index, part)


def _frames(n: int = 4) -> list[Frame]:
    """A street driven at 1 m a frame with a car overtaking at 2 m a frame, its box detected."""
    rng = np.random.default_rng(7)
    frames = []
    for k in range(n):
        centre = np.array([15.0 + 2.0 * k - 1.0 * k, 2.0, 0.0])
        street = _world(rng) - [1.0 * k, 0.0, 0.0]
        cloud = np.concatenate([street, _box(rng, centre)]).astype(np.float64)
        det = FrameDetections.from_boxes(np.array([[*centre[:2], 0.75, 4.0, 1.8, 1.5, 0.0]]))
        frames.append(Frame(k, det, cloud))
    return frames


def test_flowmot_mean_box_flow_from_the_query_path_equals_the_whole_cloud_one():
    means = {}
    for margin in (0.5, None):
        tracker = TRACKERS.create("flowmot")
        loop = OnlineLoop(tracker, EstimatorFlow(make_estimator("icp")), prepare=as_given,
                          query_margin=margin)
        rows = []
        for frame in _frames():
            boxes, prev = tracker.flow_boxes(), loop._prev
            step = loop.step(frame)
            if step.flow is not None and len(boxes):
                rows.append(mean_flow_in_boxes(prev[1], step.flow, boxes)[0])
                assert np.isnan(step.flow).any() == (margin is not None)
        means[margin] = np.concatenate(rows)
    assert len(means[None]) >= 3
    np.testing.assert_allclose(means[0.5], means[None], atol=0.01)
    # the car's flow: its own 2 m a frame less the ego's 1 m, not the static scene's -1 m
    assert (np.abs(means[None][:, 0] - 1.0) < 0.2).all()


@pytest.mark.parametrize("name", ["icp", "nn"])
def test_a_query_through_the_flow_cache_is_served_its_rows_whole_cloud_flow(tmp_path, name):
    """With an on-disk cache the source asks for (and stores) the whole cloud; a later
    query of the pair is a hit whose queried rows equal a fresh answer to the query."""
    from flowmot.cache import FlowCache

    pc1, pc2, _, box = _scene(_pose(1.0, -1.0, 0.0), np.array([2.0, 0.3, 0.0]))
    query = box.copy()
    query[::50] = True
    prev, frame = (Frame(k, FrameDetections.from_boxes(np.zeros((0, 7)))) for k in (0, 1))
    first = EstimatorFlow(make_estimator(name), FlowCache(tmp_path))
    assert not first.answers_queries  # a kept cache holds whole-cloud flow
    stored = first.flow("0000", prev, pc1, frame, pc2, query=query)
    assert np.isfinite(stored).all() and first.cache.stats.misses == 1
    again = EstimatorFlow(make_estimator(name), FlowCache(tmp_path))
    served = again.flow("0000", prev, pc1, frame, pc2, query=query)
    assert again.cache.stats.hits == 1 and again.cache.stats.misses == 0
    fresh = make_estimator(name).estimate(pc1, pc2, query=query)
    np.testing.assert_allclose(served[query], fresh[query], atol=1e-5)
    assert EstimatorFlow(make_estimator(name)).answers_queries  # no cache: the query path
