"""`flowmot track` end to end on a tiny KITTI-layout root."""

import json

import numpy as np
import pytest

kitti = pytest.importorskip("flowmot.kitti")

from flowmot.boxes import iou3d  # noqa: E402
from flowmot.cli import main  # noqa: E402
from tests.track.kitti_root import DETECTIONS, write_root  # noqa: E402


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("kitti")
    truth = write_root(path, {"0000": {"frames": 12}})
    return path, truth["0000"]


def _track(root, out, *extra):
    return main(["track", "--data", str(root), "--out", str(out), "--quiet", *extra])


def _id_map(rows, truth, calib, frames):
    """Per frame: ground-truth id -> output track id (best 3D IoU > 0.5)."""
    result = []
    for f in frames:
        mine = rows.select(rows.frame == f)
        got = {}
        if len(mine):
            iou = iou3d(truth["boxes"][f], mine.boxes_lidar(calib))
            for g, gt_id in enumerate(truth["ids"][f]):
                best = int(np.argmax(iou[g]))
                if iou[g, best] > 0.5:
                    got[int(gt_id)] = int(mine.track_id[best])
        result.append(got)
    return result


@pytest.mark.parametrize("tracker, flow", [("flowmot", "oracle"), ("flowmot", "zero"),
                                           ("ab3dmot", "zero")])
def test_both_trackers_write_results_that_kitti_reads_back(root, tmp_path, tracker, flow):
    path, truth = root
    assert _track(path, tmp_path, "--tracker", tracker, "--flow", flow) == 0
    rows = kitti.read_tracking(tmp_path / "data" / "0000.txt")
    assert rows.score is not None and len(rows)
    assert (rows.bbox[:, 2] > rows.bbox[:, 0]).all()  # 2D boxes of the detections
    calib = kitti.read_calib(kitti.calib_path(path, "0000"))
    mapping = _id_map(rows, truth, calib, range(12))
    assert all(set(m) == {1, 2, 3} for m in mapping)
    for gt_id in (1, 2, 3):
        assert len({m[gt_id] for m in mapping}) == 1  # no identity switch
    record = json.loads((tmp_path / "run.json").read_text())
    assert record["kept_frames"] == {"0000": list(range(12))}
    assert record["resolved"]["tracker"]["tracker"] == tracker
    assert record["config"]["detections"] is None  # as given; the folder found:
    assert record["resolved"]["detections"] == [DETECTIONS]
    assert record["timing"]["frames"] == 12 and record["timing"]["tracker_s"] > 0
    assert not list(tmp_path.glob(".data*"))


def test_fast_cars_flow_keeps_ids_where_zero_flow_cannot(tmp_path):
    # ~5 m a frame relative to the ego with 4 m boxes: consecutive boxes never overlap
    truth = write_root(tmp_path / "r", {"0000": {"frames": 10, "speeds": (5.0, 5.5, 6.0)}})
    calib = kitti.read_calib(kitti.calib_path(tmp_path / "r", "0000"))
    found = {}
    for flow in ("oracle", "zero"):
        assert _track(tmp_path / "r", tmp_path / flow, "--flow", flow) == 0
        rows = kitti.read_tracking(tmp_path / flow / "data" / "0000.txt")
        found[flow] = _id_map(rows, truth["0000"], calib, range(3, 10))
        record = json.loads((tmp_path / flow / "run.json").read_text())
        assert record["sequences"]["0000"]["predictions_from_flow"] > 0
    assert all(set(m) == {1, 2, 3} for m in found["oracle"])
    assert len({m[1] for m in found["oracle"]}) == 1
    assert all(not m for m in found["zero"])  # never confirmed


def test_5hz_keeps_even_frames_and_second_run_hits_the_cache(root, tmp_path):
    path, _ = root
    cache = tmp_path / "cache"
    args = ["--flow", "zero", "--hz", "5", "--cache", str(cache)]
    assert _track(path, tmp_path / "a", *args) == 0
    first = json.loads((tmp_path / "a" / "run.json").read_text())
    assert first["kept_frames"]["0000"] == list(range(0, 12, 2))
    assert first["timing"]["flow_pairs_computed"] == 5
    names = sorted(p.name for p in cache.rglob("*.npz"))
    assert names[0] == "000000_000002.npz" and len(names) == 5
    assert _track(path, tmp_path / "b", *args) == 0
    second = json.loads((tmp_path / "b" / "run.json").read_text())
    assert second["timing"]["flow_pairs_cached"] == 5
    assert second["timing"]["flow_pairs_computed"] == 0
    rows = kitti.read_tracking(tmp_path / "b" / "data" / "0000.txt")
    assert set(rows.frame.tolist()) <= set(range(0, 12, 2))


def test_drop_frames_are_left_out_and_recorded(root, tmp_path, capsys):
    path, _ = root
    for tracker in ("flowmot", "ab3dmot-dt"):
        out = tmp_path / tracker
        assert _track(path, out, "--flow", "zero", "--tracker", tracker,
                      "--drop-frames", "4, 5,30") == 0
        record = json.loads((out / "run.json").read_text())
        assert record["kept_frames"]["0000"] == [0, 1, 2, 3, 6, 7, 8, 9, 10, 11]
        assert record["config"]["drop_frames"] == [4, 5, 30]
        rows = kitti.read_tracking(out / "data" / "0000.txt")
        assert not set(rows.frame.tolist()) & {4, 5}
        assert len(set(rows.track_id[rows.frame >= 6].tolist())) == 3
    assert _track(path, tmp_path / "bad", "--flow", "zero", "--drop-frames", "4,x") == 2
    assert "--drop-frames" in capsys.readouterr().err


def test_bad_input_root_tracks_on(tmp_path):
    write_root(tmp_path / "r", {
        "0000": {"frames": 10, "skip_detection_frames": (4, 5), "empty_bin_frames": (6,),
                 "missing_bin_frames": (7,)},
        "0001": {"frames": 1},
    })
    out = tmp_path / "out"
    # FlowMOT without usable scans is refused unless asked to go on
    assert _track(tmp_path / "r", out, "--flow", "zero") == 2
    assert not out.exists()
    assert _track(tmp_path / "r", out, "--flow", "zero", "--allow-missing-lidar") == 0
    record = json.loads((out / "run.json").read_text())
    assert record["sequences"]["0000"]["missing_velodyne"] == [6, 7]  # 0-byte, missing
    assert record["kept_frames"]["0001"] == [0]
    one = kitti.read_tracking(out / "data" / "0001.txt")
    assert len(one) == 3  # a one-frame sequence outputs its detections (first-frames rule)
    rows = kitti.read_tracking(out / "data" / "0000.txt")
    assert np.isfinite(rows.location).all()
    # the two frames without detections coast: the same three ids before and after
    before = set(rows.track_id[rows.frame == 3].tolist())
    assert before == set(rows.track_id[rows.frame == 4].tolist())
    assert before == set(rows.track_id[rows.frame == 9].tolist())


def test_detection_folder_choice_errors_list_what_exists(tmp_path, capsys):
    write_root(tmp_path, {"0000": {"frames": 2}})
    (tmp_path / "detection" / "other_Car_val").mkdir()
    assert _track(tmp_path, tmp_path / "out", "--flow", "zero") == 2
    err = capsys.readouterr().err
    assert "several detection folders" in err and "other_Car_val" in err
    assert _track(tmp_path, tmp_path / "out", "--flow", "zero", "--category", "Cyclist") == 2
    assert "no detection folder" in capsys.readouterr().err
    assert _track(tmp_path, tmp_path / "out", "--flow", "zero", "--detections", DETECTIONS) == 0


def test_split_all_takes_each_sequences_own_folder(tmp_path):
    write_root(tmp_path, {"0000": {"frames": 2}, "0001": {"frames": 2}})
    detection = tmp_path / "detection"
    (detection / "sim_Car_train").mkdir()
    (detection / DETECTIONS / "0001.txt").rename(detection / "sim_Car_train" / "0001.txt")
    assert _track(tmp_path, tmp_path / "out", "--flow", "zero", "--split", "all") == 0
    record = json.loads((tmp_path / "out" / "run.json").read_text())
    assert record["resolved"]["detections"] == [DETECTIONS, "sim_Car_train"]
    assert len(kitti.read_tracking(tmp_path / "out" / "data" / "0001.txt")) == 6  # 2 frames


def test_nan_in_a_detection_file_names_file_and_line(tmp_path, capsys):
    write_root(tmp_path, {"0000": {"frames": 3}})
    path = kitti.detection_path(tmp_path, DETECTIONS, "0000")
    lines = path.read_text().splitlines()
    fields = lines[1].split(",")
    fields[10] = "nan"
    lines[1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    assert _track(tmp_path, tmp_path / "out", "--flow", "zero") == 2
    assert f"{path}:2" in capsys.readouterr().err
    assert not (tmp_path / "out" / "data").exists()


def test_nn_flow_from_flowmot_flow_is_cached_under_its_key(root, tmp_path):
    pytest.importorskip("flowmot.flow.estimators")
    path, _ = root
    args = ["--flow", "nn", "--cache", str(tmp_path / "cache")]
    assert _track(path, tmp_path / "a", *args) == 0
    record = json.loads((tmp_path / "a" / "run.json").read_text())
    assert record["resolved"]["flow_cache_key"] == "nn"
    assert record["timing"]["flow_pairs_computed"] == 11
    assert (tmp_path / "cache" / "nn" / "0000" / "000000_000001.npz").is_file()
    assert record["sequences"]["0000"]["predictions_from_flow"] > 0
