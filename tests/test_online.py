"""flowmot.online: one online loop, trackers that take flow only, no name test of a registry
entry, eval-flow's estimator names from the registry."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np

from flowmot.cli import main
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
