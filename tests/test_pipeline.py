"""flowmot.online and flowmot.pipeline: frames from any source in, per-frame tracklets out,
online; a root's split into result files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowmot import kitti, preprocess
from flowmot.cli import main
from flowmot.config import record as record_of
from flowmot.errors import InputError
from flowmot.flow.estimators import ESTIMATORS, Estimator
from flowmot.flow.oracle import BoxOracleFlow, ego_motion
from flowmot.online import EstimatorFlow, Frame, flow_source, kitti_frames, track_sequence
from flowmot.pipeline import TrackConfig, track_root
from flowmot.track import TRACKERS, FlowMOTTracker, FrameDetections
from tests.track.kitti_root import DETECTIONS, write_root


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("kitti")
    write_root(path, {"0000": {"frames": 10}})
    return path


def _by_hand(root, sequence="0000"):
    """A second implementation of the online loop, straight on the tracker and the oracle."""
    reader = kitti.KittiSequence(root, sequence, detections=DETECTIONS, load_points=False)
    half_fov = preprocess.camera_half_fov_deg(reader.calib)
    tracker, prev, out = FlowMOTTracker(), None, []
    for f in reader.frame_ids:
        frame = reader[f]
        dets = frame.detections.of_type("Car")
        detections = FrameDetections.from_boxes(dets.boxes_lidar(reader.calib), dets.score,
                                                "Car", dets.bbox, dets.alpha)
        points = preprocess.flow_input_points(kitti.read_velodyne(reader.velodyne_path(f)),
                                              half_fov)
        labels = frame.labels.without_dontcare()
        boxes, ids = labels.boxes_lidar(reader.calib), labels.track_id
        flow = None
        if prev is not None:
            oracle = BoxOracleFlow(prev[1], prev[2], boxes, ids,
                                   ego_motion(prev[3], frame.pose_world_lidar))
            flow = oracle.estimate(prev[0], points)
        out.append(tracker.update(detections, points=points, flow=flow))
        prev = (points, boxes, ids, frame.pose_world_lidar)
    return out


def test_track_sequence_is_the_online_loop(root):
    reader = kitti.KittiSequence(root, "0000", detections=DETECTIONS, load_points=False)
    steps = list(track_sequence(
        kitti_frames(reader, reader.frame_ids, "Car", with_labels=True), TRACKERS.create("flowmot"),
        flow_source("oracle"), sequence="0000",
        half_fov_deg=preprocess.camera_half_fov_deg(reader.calib)))
    expected = _by_hand(root)
    assert [s.index for s in steps] == list(range(10))
    for step, want in zip(steps, expected, strict=True):
        np.testing.assert_array_equal(step.tracklets.track_ids, want.track_ids)
        np.testing.assert_allclose(step.tracklets.boxes_lidar, want.boxes_lidar, atol=1e-12)
    assert steps[0].flow is None and all(s.flow is not None for s in steps[1:])
    assert {len(s.tracklets) for s in steps} == {3}  # three cars, all tracked throughout


def test_track_root_writes_what_the_command_writes(root, tmp_path):
    config = TrackConfig(tracker="flowmot", flow="oracle", hz=5, split="all", progress=False)
    done = track_root(root, tmp_path / "lib", config)
    assert main(["track", "--data", str(root), "--out", str(tmp_path / "cli"), "--split", "all",
                 "--flow", "oracle", "--hz", "5", "--quiet"]) == 0
    for name in ("data/0000.txt",):
        assert (tmp_path / "lib" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    record = json.loads((tmp_path / "cli" / "run.json").read_text())
    assert record["kept_frames"] == done.record["kept_frames"] == {"0000": [0, 2, 4, 6, 8]}
    assert record["resolved"]["flow_cache_key"] == "oracle-boxes-v1"
    assert record["config"] == {"data": str(root.resolve()), **record_of(config),
                                "progress": False}  # the config as used, flag for flag
    assert len(done.rows["0000"]) == record["sequences"]["0000"]["rows"] > 0


def test_frames_are_consumed_one_at_a_time():
    """Each frame is tracked before the next is asked for: a live source works."""
    asked = []

    def frames():
        for i in range(5):
            asked.append(i)
            box = np.array([[10.0 + i, 0, 0, 4, 2, 1.5, 0]])
            yield Frame(i, FrameDetections.from_boxes(box), points=None)

    for step in track_sequence(frames(), TRACKERS.create("ab3dmot")):
        assert asked[-1] == step.index
    assert asked == list(range(5))


class _Shift(Estimator):
    """A toy estimator: every point moves 1 m forward."""

    cache_key = "toy-shift"

    def _estimate(self, pc1, pc2):
        return np.tile(np.float32([1.0, 0, 0]), (len(pc1), 1))


def test_a_toy_estimator_is_one_class_and_one_registration(root, tmp_path):
    ESTIMATORS.register("toy", lambda **_: _Shift(), summary="1 m forward", replace=True)
    try:
        assert main(["track", "--data", str(root), "--out", str(tmp_path), "--split", "all",
                     "--flow", "toy", "--no-cache", "--quiet"]) == 0
        record = json.loads((tmp_path / "run.json").read_text())
        assert record["config"]["flow"] == "toy"
        assert record["resolved"]["flow_cache_key"] == "toy-shift"
        assert record["timing"]["flow_pairs_computed"] == 9
        assert record["sequences"]["0000"]["predictions_from_flow"] > 0
    finally:
        ESTIMATORS.unregister("toy")
    assert "toy" not in ESTIMATORS


def test_a_toy_tracker_is_one_registration(root, tmp_path):
    calls = []

    class Counting(FlowMOTTracker):
        def update(self, detections, points=None, flow=None, frame_gap=None):
            calls.append(flow is not None)
            return super().update(detections, points=points, flow=flow, frame_gap=frame_gap)

    TRACKERS.register("toy-tracker", lambda **_: Counting(), uses_flow=True, label="Toy",
                      replace=True)
    try:
        assert main(["track", "--data", str(root), "--out", str(tmp_path), "--split", "all",
                     "--tracker", "toy-tracker", "--flow", "nn", "--no-cache", "--quiet"]) == 0
    finally:
        TRACKERS.unregister("toy-tracker")
    assert calls == [False] + [True] * 9  # it was given flow, as its capability asks


def test_registries_answer_capabilities():
    assert TRACKERS.names(uses_flow=True) == ("flowmot",)
    assert set(TRACKERS.names()) == {"flowmot", "ab3dmot", "ab3dmot-dt"}
    assert ESTIMATORS.entry("oracle").needs_labels and ESTIMATORS.entry("oracle").per_pair
    assert ESTIMATORS.entry("truth").needs_truth and not ESTIMATORS.entry("truth").per_pair
    assert isinstance(flow_source("nn"), EstimatorFlow)


def test_bad_names_are_one_line_errors(root, tmp_path, capsys):
    with pytest.raises(InputError, match="choose from flowmot, ab3dmot, ab3dmot-dt"):
        track_root(root, tmp_path, TrackConfig(tracker="nope", split="all", progress=False))
    with pytest.raises(InputError, match="needs the true flow"):
        flow_source("truth")
    assert main(["track", "--data", str(root), "--out", str(tmp_path), "--flow", "truth"]) == 2
    assert "invalid choice: 'truth'" in capsys.readouterr().err
    assert not (tmp_path / "data").exists()


def test_help_imports_no_torch_or_scipy():
    """The registries behind the CLI choices are read lazily: `flowmot --help` stays light
    (no torch, no scipy; numpy comes with the simulate command's detector presets)."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; from flowmot.cli import build_parser; build_parser().format_help(); "
            "print(sorted(m for m in ('torch', 'scipy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=60)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr
