"""flowmot.online: one online loop, trackers that take flow only, no name test of a registry
entry, eval-flow's estimator names from the registry."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np

from flowmot.cli import main
from flowmot.flow.base import Estimator
from flowmot.flow.estimators import ESTIMATORS
from flowmot.online import (
    EstimatorFlow,
    FieldOfView,
    Frame,
    OnlineLoop,
    as_given,
    track_sequence,
)
from flowmot.track import TRACKERS, FlowMOTTracker, FrameDetections

PACKAGE = Path(__file__).resolve().parents[1] / "flowmot"


def test_the_loop_asks_the_flow_source_for_each_consecutive_pair():
    """A spy estimator behind the loop's flow source sees every (previous, current) pair of
    prepared clouds, in order, and the tracker gets exactly its flow."""
    calls, given = [], []

    class Spy:
        cache_key = "spy"

        def estimate(self, pc1, pc2):
            calls.append((pc1.copy(), pc2.copy()))
            return np.full((len(pc1), 3), 0.5, np.float32)

    class Recording(FlowMOTTracker):
        def update(self, detections, points=None, flow=None, frame_gap=None):
            given.append(None if flow is None else flow.copy())
            return super().update(detections, points=points, flow=flow, frame_gap=frame_gap)

    rng = np.random.default_rng(0)
    clouds = [rng.uniform(-20, 20, (50 + k, 3)) for k in range(4)]
    box = np.array([[10.0, 0, 0, 4, 2, 1.5, 0]])
    frames = [Frame(k, FrameDetections.from_boxes(box), clouds[k]) for k in range(4)]
    loop = OnlineLoop(Recording(), EstimatorFlow(Spy()), prepare=as_given)
    steps = [loop.step(frame) for frame in frames]
    assert len(calls) == 3
    for k, (pc1, pc2) in enumerate(calls, start=1):
        np.testing.assert_array_equal(pc1, clouds[k - 1])
        np.testing.assert_array_equal(pc2, clouds[k])
    assert given[0] is None and all(g.shape == (50 + k - 1, 3) for k, g in
                                    enumerate(given[1:], start=1))
    assert steps[0].flow is None and all((s.flow == 0.5).all() for s in steps[1:])


def test_the_step_loop_and_the_generator_agree():
    rng = np.random.default_rng(1)
    frames = [Frame(k, FrameDetections.from_boxes(np.array([[10.0 + k, 0, 0, 4, 2, 1.5, 0]])),
                    rng.uniform(-30, 30, (400, 3))) for k in range(5)]
    source = EstimatorFlow(ESTIMATORS.create("nn"))
    loop = OnlineLoop(TRACKERS.create("flowmot"), source, prepare=FieldOfView(180.0))
    by_step = [loop.step(f) for f in frames]
    by_generator = list(track_sequence(frames, TRACKERS.create("flowmot"), source,
                                       half_fov_deg=180.0))
    for a, b in zip(by_step, by_generator, strict=True):
        np.testing.assert_array_equal(a.tracklets.boxes_lidar, b.tracklets.boxes_lidar)
        np.testing.assert_array_equal(a.points, b.points)


def test_trackers_hold_no_estimator():
    """Flow reaches a tracker only through ``update(..., flow=)``."""
    assert "estimator" not in inspect.signature(FlowMOTTracker).parameters
    for name in TRACKERS.names():
        tracker = TRACKERS.create(name)
        assert not hasattr(tracker, "estimator"), name
        assert "flow" in inspect.signature(tracker.update).parameters


#: (file, name, why) of the comparisons with a registered name that test something else.
NOT_REGISTRY_NAMES = {
    ("rl.py", "truth", "the wrapped env's observation mode, not the flow estimator"),
}


def _name_tests() -> set[tuple[str, str]]:
    """(file, string) of every ``x == "name"`` / ``!=`` / ``in (...)`` on a registered
    tracker or flow estimator name in flowmot/."""
    names = set(TRACKERS.names()) | set(ESTIMATORS.names())
    found = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Compare):
                continue
            if not any(isinstance(op, ast.Eq | ast.NotEq | ast.In | ast.NotIn)
                       for op in node.ops):
                continue
            for part in [node.left, *node.comparators]:
                values = part.elts if isinstance(part, ast.Tuple | ast.List | ast.Set) \
                    else [part]
                for value in values:
                    if isinstance(value, ast.Constant) and value.value in names:
                        found.add((str(path.relative_to(PACKAGE)), value.value))
    return found


def test_no_module_tests_a_registry_name():
    allowed = {(path, name) for path, name, _ in NOT_REGISTRY_NAMES}
    assert _name_tests() - allowed == set()
    assert allowed <= _name_tests()  # each exception is still needed


def test_eval_flow_refuses_the_box_oracle_by_name(capsys):
    assert main(["eval-flow", "--data", "nowhere", "--estimator", "oracle"]) == 2
    err = capsys.readouterr().err
    assert "--estimator truth" in err and "per frame pair" in err and len(err.splitlines()) == 1


def test_eval_flow_offers_the_registry(capsys):
    assert main(["eval-flow", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in ESTIMATORS.names(per_pair=False):
        assert name in text


class _QuerySpy(Estimator):
    """An estimator (the shared base class, so it answers queries) recording each query."""

    cache_key = "query-spy"

    def __init__(self):
        self.queries = []

    def _estimate(self, pc1, pc2):
        return np.full((len(pc1), 3), 0.25, np.float32)

    def estimate(self, pc1, pc2, query=None):
        self.queries.append(None if query is None else np.asarray(query).copy())
        return super().estimate(pc1, pc2, query=query)


def _street_frames(n=4):
    """A car box 10 m ahead (its points inside it) in a cloud of 400 scattered points."""
    rng = np.random.default_rng(3)
    box = np.array([[10.0, 0, 0.75, 4, 2, 1.5, 0]])
    car = rng.uniform([8.2, -0.9, 0.1], [11.8, 0.9, 1.4], (60, 3))
    return [Frame(k, FrameDetections.from_boxes(box),
                  np.concatenate([rng.uniform(-30, 30, (400, 3)), car])) for k in range(n)]


def test_the_registry_says_which_tracker_reads_flow_in_boxes():
    assert TRACKERS.names(reads_flow_in_boxes=True) == ("flowmot",)
    built = TRACKERS.create("flowmot")
    assert TRACKERS.entry_of(built) is TRACKERS.entry("flowmot")
    assert TRACKERS.entry_of(FlowMOTTracker()) is None  # not built by the registry


def test_only_a_tracker_with_the_capability_gets_the_query_path():
    """The same FlowMOT tracker class: built by the registry (``reads_flow_in_boxes``) the
    loop asks for the points near its tracklets' boxes; built directly, the registry cannot
    vouch for it and the loop asks for the whole cloud; AB3DMOT (no capability) too."""
    asked = {}
    for label, tracker in (("registry", TRACKERS.create("flowmot")),
                           ("direct", FlowMOTTracker()),
                           ("ab3dmot", TRACKERS.create("ab3dmot"))):
        spy = _QuerySpy()
        loop = OnlineLoop(tracker, EstimatorFlow(spy), prepare=as_given)
        steps = [loop.step(frame) for frame in _street_frames()]
        asked[label] = spy.queries
        whole = all(np.isfinite(s.flow).all() for s in steps[1:])
        assert whole == (label != "registry"), label
    assert len(asked["registry"]) == 3 and asked["registry"][0] is not None
    near_car = asked["registry"][-1]
    assert 60 <= near_car.sum() < 460  # the car's points and a few neighbours, not the street
    assert near_car[400:].all()
    assert all(q is None for q in asked["direct"] + asked["ab3dmot"])
