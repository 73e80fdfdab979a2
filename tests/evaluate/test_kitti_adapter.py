"""The KITTI adapter and `flowmot evaluate` on tiny files with exact expected values."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flowmot.cli import main
from flowmot.evaluate import CORRECTED, SCRIPT
from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.metrics import evaluate_sequences
from flowmot.kitti import TrackingRows
from tests.evaluate.kitti_files import as_results, car_box, dontcare, four_cars, rows, write_case


def evaluate_dir(root, res, category="Car", iou=0.25, metric="3d", protocol=SCRIPT, **kw):
    loaded = [ka.load_sequence(root, "0000", res, metric=metric, protocol=protocol, **kw)]
    data = [item.category(category) for item in loaded]
    return evaluate_sequences(data, category, iou, metric, protocol=protocol).to_dict()


def test_iou2d_devkit_definition():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30]])
    assert ka.iou2d(a, b)[0].tolist() == pytest.approx([50 / 150, 0.0])
    assert ka.iou2d(a, b, criterion="a")[0].tolist() == pytest.approx([0.5, 0.0])


@pytest.mark.parametrize("metric", ["3d", "2d"])
@pytest.mark.parametrize("protocol, score", [(SCRIPT, 0.5), (CORRECTED, 0.9)])
def test_perfect_tracker_identical_boxes(tmp_path, metric, protocol, score):
    # (the script protocol gives sAMOTA 0 at score 0.9: test_samota, test_script_protocol)
    gt = four_cars()
    root, res = write_case(tmp_path, {"0000": rows(gt, False)},
                           {"0000": rows(as_results(gt, score), True)})
    d = evaluate_dir(root, res, metric=metric, iou=0.25 if metric == "3d" else 0.5,
                     protocol=protocol)
    assert d["sAMOTA"] == 1.0 and d["MOTA"] == 1.0
    assert d["MOTP"] == 1.0  # identical boxes: IoU exactly 1, never NaN
    assert (d["IDS"], d["FRAG"], d["FP"], d["FN"], d["TP"]) == (0, 0, 0, 0, 120)
    assert d["HOTA"] == pytest.approx(1.0)


def test_reference_values_switch_and_false_positive(tmp_path):
    gt = four_cars()
    trk = as_results(gt)
    trk = [(f, 999 if (tid == 100 and f >= 15) else tid, k, b, s) for f, tid, k, b, s in trk]
    trk.append((7, 555, "Car", car_box(45.0, 4.0), 0.5))  # an extra false positive
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(trk, True)})
    d = evaluate_dir(root, res)
    assert (d["IDS"], d["FRAG"], d["FP"]) == (1, 1, 1)
    assert d["MOTA"] == pytest.approx(1 - 2 / 120)
    # sMOTA reaches 1 everywhere except at recall 1: 1 - 2/120
    assert d["sAMOTA"] == pytest.approx((39 + 1 - 2 / 120) / 40)


def test_dontcare_region_in_2d(tmp_path):
    gt = [(f, 0, "Car", car_box(15.0)) for f in range(3)]
    fp_in, fp_out = car_box(25.0, 6.0), car_box(25.0, -6.0)
    trk = as_results(gt) + [(1, 7, "Car", fp_in, 0.5), (2, 8, "Car", fp_out, 0.5)]
    labels = rows(gt, False)
    probe = rows([(1, 7, "Car", fp_in, 0.5)], True)
    x1, y1, x2, y2 = probe.bbox[0]
    # a DontCare box covering 60 % of the first false positive's 2D box
    labels = TrackingRows.concat([labels, dontcare(1, [x1 - 5, y1 - 5, x1 + 0.6 * (x2 - x1),
                                                       y2 + 5])])
    root, res = write_case(tmp_path, {"0000": labels}, {"0000": rows(trk, True)})
    d = evaluate_dir(root, res)
    assert d["FP"] == 1 and d["FN"] == 0 and d["TP"] == 3


def test_dontcare_below_half_still_counts(tmp_path):
    gt = [(0, 0, "Car", car_box(15.0))]
    fp = car_box(25.0, 6.0)
    probe = rows([(0, 7, "Car", fp, 0.5)], True)
    x1, y1, x2, y2 = probe.bbox[0]
    labels = TrackingRows.concat([rows(gt, False),
                                  dontcare(0, [x1, y1, x1 + 0.4 * (x2 - x1), y2])])
    root, res = write_case(tmp_path, {"0000": labels},
                           {"0000": rows(as_results(gt) + [(0, 7, "Car", fp, 0.5)], True)})
    assert evaluate_dir(root, res)["FP"] == 1


def test_truncated_and_occluded_ground_truth_ignored(tmp_path):
    gt = [(f, 0, "Car", car_box(15.0)) for f in range(4)]
    gt += [(f, 1, "Car", car_box(30.0, 5.0), 1, 0) for f in range(4)]  # truncated
    gt += [(f, 2, "Car", car_box(40.0, -5.0), 0, 3) for f in range(4)]  # occlusion unknown
    trk = as_results(gt[:4]) + [(f, 101, "Car", car_box(30.0, 5.0), 0.5) for f in range(2)]
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(trk, True)})
    d = evaluate_dir(root, res)
    assert d["n_gt"] == 4
    assert (d["FN"], d["FP"], d["MOTA"]) == (0, 0, 1.0)
    assert d["TP"] == 6  # the original counts matches to ignored ground truth in TP


def test_van_is_cars_neighbour_and_short_boxes_are_ignored(tmp_path):
    gt = [(0, 0, "Car", car_box(15.0)), (0, 1, "Van", car_box(25.0, 5.0))]
    trk = [(0, 10, "Car", car_box(15.0), 0.5),
           (0, 11, "Car", car_box(25.0, 5.0), 0.5),  # on the Van: neither TP-counted FP
           (0, 12, "Van", car_box(35.0, -5.0), 0.5),  # unmatched neighbour: ignored
           (0, 13, "Car", car_box(70.0, 0.0), 0.5)]  # far away: < 25 px tall, ignored
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(trk, True)})
    loaded = ka.load_sequence(root, "0000", res)
    assert loaded.trk_height[3] <= 25 < loaded.trk_height[0]
    d = evaluate_dir(root, res)
    assert (d["FP"], d["FN"], d["n_gt"]) == (0, 0, 1)


def test_person_rows_dropped_unless_neighbour(tmp_path):
    gt = [(0, 0, "Pedestrian", car_box(12.0, 0.0, 0.8, "ped")),
          (0, 1, "Person", car_box(14.0, 3.0, 0.8, "ped"))]
    trk = [(0, 10, "Pedestrian", car_box(12.0, 0.0, 0.8, "ped"), 0.5),
           (0, 11, "Pedestrian", car_box(14.0, 3.0, 0.8, "ped"), 0.5)]
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(trk, True)})
    loaded = ka.load_sequence(root, "0000", res)
    original = evaluate_sequences([loaded.category("Pedestrian")], "Pedestrian", 0.25).to_dict()
    fixed = evaluate_sequences(
        [loaded.category("Pedestrian", ka.IgnoreRules(person_is_neighbour=True))],
        "Pedestrian", 0.25).to_dict()
    assert original["FP"] == 1 and fixed["FP"] == 0


def test_dontcare_typed_result_rows_are_not_cars(tmp_path):
    gt = [(0, 0, "Car", car_box(15.0))]
    trk = as_results(gt) + [(0, 9, "DontCare", car_box(30.0, 5.0), 0.5)]
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(trk, True)})
    assert evaluate_dir(root, res)["FP"] == 0


def test_results_without_2d_boxes_are_flagged(tmp_path):
    gt = four_cars(3)
    trk = rows(as_results(gt), True)
    trk.bbox[:] = -1.0
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": trk})
    notes = ka.load_sequence(root, "0000", res).notes
    assert any("can never count as FP" in n for n in notes)


def shuffled_copy(src, dst, seed):
    lines = src.read_text().splitlines()
    random.Random(seed).shuffle(lines)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(lines) + "\n")


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 10**6))
def test_shuffling_result_lines_changes_no_number(tmp_path_factory, seed):
    from flowmot.evaluate.synthetic import write_synthetic

    tmp = tmp_path_factory.mktemp("shuffle")
    write_synthetic(tmp / "root", tmp / "res", {"0000": 25}, objects_per_frame=6, seed=seed % 7)
    shuffled_copy(tmp / "res" / "data" / "0000.txt", tmp / "shuf" / "data" / "0000.txt", seed)
    for category in ka.CATEGORIES:
        a = evaluate_dir(tmp / "root", tmp / "res", category)
        b = evaluate_dir(tmp / "root", tmp / "shuf", category)
        assert a == b


# ------------------------------------------------------------------ the CLI
def cli(root, res, *extra):
    return main(["evaluate", "--data", str(root), "--results", str(res), *extra])


def test_cli_table_json_png(tmp_path, capsys):
    gt = four_cars()
    root, res = write_case(tmp_path, {"0000": rows(gt, False)},
                           {"0000": rows(as_results(gt), True)})
    out_json = tmp_path / "m.json"
    assert cli(root, res, "--category", "all", "--json", str(out_json)) == 0
    text = capsys.readouterr()
    assert "Car" in text.out and "100.00" in text.out
    assert "Pedestrian" in text.out and "no ground truth" in text.out
    data = json.loads(out_json.read_text())
    assert data["Car"]["sAMOTA"] == 1.0 and data["Car"]["frames"] == 30
    for key in ("iou_threshold", "sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG",
                "TP", "FP", "FN", "frames"):
        assert key in data["Car"]
    assert data["Pedestrian"]["status"] == "no ground truth"
    assert (res / "eval" / "curves_3d_iou0.25.png").stat().st_size > 1000
    assert (res / "eval" / "summary_3d_iou0.25.txt").read_text().startswith("== Car")


def test_cli_kept_frames_from_run_json(tmp_path, capsys):
    gt = four_cars(10)
    even = [e for e in as_results(gt) if e[0] % 2 == 0]
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": rows(even, True)})
    out_json = tmp_path / "m.json"
    assert cli(root, res, "--json", str(out_json)) == 0
    assert json.loads(out_json.read_text())["Car"]["FN"] == 20  # odd frames all missed
    (res / "run.json").write_text(json.dumps({"kept_frames": {"0000": [0, 2, 4, 6, 8]}}))
    assert cli(root, res, "--json", str(out_json), "--frame-set", "kept") == 0
    d = json.loads(out_json.read_text())["Car"]
    assert (d["FN"], d["MOTA"], d["frames"]) == (0, 1.0, 5)
    # the script's: every frame of the sequence is a frame, ground truth from the kept ones
    assert cli(root, res, "--json", str(out_json)) == 0
    d = json.loads(out_json.read_text())["Car"]
    assert (d["FN"], d["MOTA"], d["frames"], d["FAR"]) == (0, 1.0, 10, 0.0)
    (res / "run.json").write_text(json.dumps({"config": {"hz": 5, "keep_every": 2}}))
    assert cli(root, res, "--json", str(out_json), "--protocol", "corrected") == 0
    assert json.loads(out_json.read_text())["Car"]["frames"] == 5
    (res / "run.json").unlink()
    assert cli(root, res, "--json", str(out_json), "--frames-every", "2") == 0
    assert json.loads(out_json.read_text())["Car"]["MOTA"] == 1.0
    (res / "run.json").write_text(json.dumps({"kept_frames": {"0000": [0, 40]}}))
    assert cli(root, res) == 2
    assert "kept frame 40 is not in sequence 0000" in capsys.readouterr().err


def error_of(capsys, code_and_args):
    root, res, *extra = code_and_args
    assert cli(root, res, *extra) == 2
    return capsys.readouterr().err.strip()


def test_bad_input_messages(tmp_path, capsys):
    gt = four_cars(3)
    good = rows(as_results(gt), True)
    root, res = write_case(tmp_path, {"0000": rows(gt, False)}, {"0000": good})

    # results for a sequence the labels lack
    (res / "data" / "0007.txt").write_text("")
    err = error_of(capsys, (root, res))
    assert "0007.txt" in err and "no label file" in err
    (res / "data" / "0007.txt").unlink()

    path = res / "data" / "0000.txt"
    text = path.read_text().splitlines()
    # a frame the sequence lacks
    path.write_text("\n".join(text + [text[0].replace("0 100", "50 100", 1)]) + "\n")
    err = error_of(capsys, (root, res))
    assert f"{path}:{len(text) + 1}:" in err and "frame 50" in err
    # a duplicate (frame, id) pair
    path.write_text("\n".join(text + [text[0]]) + "\n")
    err = error_of(capsys, (root, res))
    assert f"{path}:{len(text) + 1}:" in err and "duplicate (frame, id)" in err
    # wrong column count
    path.write_text("\n".join(text + ["0 1 Car 0 0"]) + "\n")
    err = error_of(capsys, (root, res))
    assert f"{path}:{len(text) + 1}:" in err
    # 17 columns: no score
    path.write_text("\n".join(" ".join(t.split()[:17]) for t in text) + "\n")
    err = error_of(capsys, (root, res))
    assert "score column is missing" in err
    assert cli(root, res, "--allow-missing-scores") == 0
    # empty results for the category
    path.write_text("")
    err = error_of(capsys, (root, res))
    assert "no tracker output" in err
    # missing results file for a sequence of the split
    path.unlink()
    err = error_of(capsys, (root, res))
    assert "no results for sequence 0000" in err
    # an unknown category
    path.write_text("\n".join(text) + "\n")
    err = error_of(capsys, (root, res, "--category", "Tram"))
    assert "unknown category" in err
