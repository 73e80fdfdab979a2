"""The detector commands on real KITTI label types and hostile input.

`flowmot detect`, `detector-stats` and `fit-detector` read labels as KITTI's devkit does
(every type it knows, `Person` included); a model JSON or a statistics JSON that is not
what it claims is refused in one line naming the file and the key; labels that would
change results silently (a duplicate (frame, id), a box a billion metres away) are
refused; and a detection folder `detect` did not write is never replaced.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti
from flowmot.detector import DEFAULT_DETECTOR
from flowmot.detector.model import read_model, write_model
from tests.detector.conftest import model_of, simple_model, write_label_root
from tests.reliability.conftest import assert_one_line_error, run_cli

# Every object type of KITTI's tracking devkit (evaluate_tracking.py's classes plus the
# label files' own `Person`, `Misc` and `DontCare`).
DEVKIT_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Person", "Cyclist",
                "Tram", "Misc", "DontCare")


@pytest.fixture()
def label_root(tmp_path) -> Path:
    return write_label_root(tmp_path / "labels", n_tracks=4, n_frames=12)


def _label_lines(root: Path) -> list[str]:
    return (root / "label_02" / "0000.txt").read_text().splitlines()


def _write_lines(root: Path, lines: list[str]) -> None:
    (root / "label_02" / "0000.txt").write_text("\n".join(lines) + "\n")


def _with_every_devkit_type(root: Path) -> Path:
    """Append, in frame 0, one row of every devkit type (ids 100...; DontCare's id -1)."""
    lines = _label_lines(root)
    template = lines[0].split(" ")
    for k, name in enumerate(DEVKIT_TYPES):
        row = list(template)
        row[1], row[2] = ("-1" if name == "DontCare" else str(100 + k)), name
        row[13] = f"{float(template[13]) + 3.0 * (k + 1):.6f}"  # x: apart from the others
        lines.append(" ".join(row))
    _write_lines(root, lines)
    return root


def test_every_devkit_type_is_read_by_detect_stats_and_fit(label_root, tmp_path, capsys):
    _with_every_devkit_type(label_root)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", out,
                           "--no-progress")
    assert code == 0, err
    code, printed, err = run_cli(capsys, "detector-stats", "--data", label_root,
                                 "--detections-root", out, "--detections", DEFAULT_DETECTOR,
                                 "--split", "all", "--category", "Car", "Pedestrian",
                                 "--reference")
    assert code == 0, err
    assert "Car: 49 labels" in printed  # 4 tracks x 12 frames + the appended Car
    assert "Pedestrian: 1 labels" in printed  # Person and Person_sitting are not Pedestrian
    code, _, err = run_cli(capsys, "fit-detector", "--data", label_root, "--detections-root",
                           out, "--detections", DEFAULT_DETECTOR, "--split", "all",
                           "--category", "Car", "--out", tmp_path / "fit.json")
    assert code == 0, err


def test_an_unknown_type_is_refused_naming_the_line(label_root, tmp_path, capsys):
    lines = _label_lines(label_root)
    lines[3] = lines[3].replace(" Car ", " Lorry ")
    _write_lines(label_root, lines)
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", tmp_path / "o",
                           "--no-progress")
    assert_one_line_error(code, err, "0000.txt:4", "Lorry")
    assert not (tmp_path / "o" / "detection" / f"{DEFAULT_DETECTOR}_Car_all").exists()


def test_duplicate_frame_and_id_labels_are_refused(label_root, tmp_path, capsys):
    lines = _label_lines(label_root)
    _write_lines(label_root, lines + [lines[5]])
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", tmp_path / "o",
                           "--no-progress")
    assert_one_line_error(code, err, f"0000.txt:{len(lines) + 1}", "duplicate (frame, id)")


def test_a_label_a_billion_metres_away_is_refused(label_root, tmp_path, capsys):
    lines = _label_lines(label_root)
    row = lines[2].split(" ")
    row[15] = "1000000000.0"  # z (camera depth)
    lines[2] = " ".join(row)
    _write_lines(label_root, lines)
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", tmp_path / "o",
                           "--no-progress")
    assert_one_line_error(code, err, "0000.txt:3", "farther than")


def _model_json(tmp_path: Path) -> Path:
    path = tmp_path / "m.json"
    write_model(path, model_of(simple_model(), "toy"))
    return path


def test_a_model_with_a_400_digit_integer_is_refused(tmp_path, label_root, capsys):
    path = _model_json(tmp_path)
    data = json.loads(path.read_text())
    text = json.dumps(data).replace('"z_std": 0.05', '"z_std": ' + "9" * 400)
    path.write_text(text)
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", tmp_path / "o",
                           "--detector", path, "--no-progress")
    assert_one_line_error(code, err, "m.json", "z_std", "finite")


def test_a_utf16_model_is_refused(tmp_path, label_root, capsys):
    path = _model_json(tmp_path)
    path.write_bytes(path.read_text().encode("utf-16"))
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--out", tmp_path / "o",
                           "--detector", path, "--no-progress")
    assert_one_line_error(code, err, "m.json", "UTF-8")


def test_a_model_with_a_duplicate_key_is_refused(tmp_path):
    path = _model_json(tmp_path)
    path.write_text(path.read_text().replace('"name": "toy"', '"name": "toy", "name": "other"'))
    with pytest.raises(Exception, match="duplicate key 'name'"):
        read_model(path)


def test_a_model_without_a_category_says_so_and_writes_no_folder(tmp_path, label_root, capsys):
    path = _model_json(tmp_path)  # Car only, as fit-detector writes for a Car-only root
    code, printed, err = run_cli(capsys, "detect", "--data", label_root, "--out",
                                 tmp_path / "o", "--detector", path, "--no-progress")
    assert code == 0, err
    assert "note:" in err and "Pedestrian, Cyclist" in err
    assert (tmp_path / "o" / "detection" / "toy_Car_all" / "0000.txt").is_file()
    assert not (tmp_path / "o" / "detection" / "toy_Pedestrian_all").exists()


@pytest.mark.parametrize("content, needle", [({"Car": {}}, "recall_by_range"),
                                             ({"Car": "x"}, "recall_by_range"),
                                             ({"Car": {"recall_by_range": ["a"] * 7}},
                                              "recall_by_range.0")])
def test_compare_with_statistics_that_are_not_statistics(label_root, tmp_path, capsys,
                                                         content, needle):
    out = tmp_path / "out"
    assert run_cli(capsys, "detect", "--data", label_root, "--out", out, "--no-progress")[0] == 0
    other = tmp_path / "other.json"
    other.write_text(json.dumps(content))
    code, _, err = run_cli(capsys, "detector-stats", "--data", label_root, "--detections-root",
                           out, "--detections", DEFAULT_DETECTOR, "--split", "all",
                           "--compare", other)
    assert_one_line_error(code, err, "other.json", needle)


def test_detect_never_replaces_detections_it_did_not_write(label_root, capsys):
    # A simulated root's own scan-based detections, where `detect --split val` writes by
    # default (--out = the root).
    theirs = label_root / "detection" / f"{DEFAULT_DETECTOR}_Car_all"
    theirs.mkdir(parents=True)
    (theirs / "0000.txt").write_text("0,2,0.5,0.5,9,9,1.5,1.6,1.8,4.0,0,1.0,10.0,0.1,0.5\n")
    before = (theirs / "0000.txt").read_bytes()
    code, _, err = run_cli(capsys, "detect", "--data", label_root, "--no-progress")
    assert_one_line_error(code, err, "not written by flowmot detect")
    assert (theirs / "0000.txt").read_bytes() == before
    assert sorted(p.name for p in (label_root / "detection").iterdir()) == [theirs.name]


def test_detect_replaces_its_own_earlier_replay(label_root, tmp_path, capsys):
    out = tmp_path / "o"
    assert run_cli(capsys, "detect", "--data", label_root, "--out", out, "--no-progress",
                   "--seed", "1")[0] == 0
    path = out / "detection" / f"{DEFAULT_DETECTOR}_Car_all" / "0000.txt"
    first = kitti.read_detections(path)
    assert run_cli(capsys, "detect", "--data", label_root, "--out", out, "--no-progress",
                   "--seed", "2")[0] == 0
    second = kitti.read_detections(path)
    assert len(first) != len(second) or not np.allclose(first.score, second.score)
