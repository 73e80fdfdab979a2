"""KITTI files that would silently change results are refused with file:line:
unknown label types, detection or label frames outside the sequence, result ids below -1,
split entries that are paths."""

from __future__ import annotations

import shutil

import pytest

from flowmot import kitti
from flowmot.errors import KittiFormatError
from tests.reliability.conftest import assert_one_line_error, run_cli


@pytest.fixture
def root(track_root, tmp_path):
    copy = tmp_path / "root"
    shutil.copytree(track_root, copy)
    return copy


def _edit_line(path, number, column, value, sep=" "):
    lines = path.read_text().splitlines()
    tokens = lines[number - 1].split(sep)
    tokens[column] = value
    lines[number - 1] = sep.join(tokens)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("bad_type", ["car", "Bus", "Cars"])
def test_unknown_label_type_is_refused_with_file_line_and_count(bad_type, root):
    labels = kitti.label_path(root, "0000")
    _edit_line(labels, 4, 2, bad_type)
    _edit_line(labels, 9, 2, bad_type)
    with pytest.raises(KittiFormatError, match=rf"{labels}:4: unknown object type "
                                               rf"'{bad_type}' \(2 rows"):
        kitti.KittiSequence(root, "0000", load_points=False)


def test_every_type_in_the_real_kitti_labels_is_known():
    from pathlib import Path

    real = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / \
        "kitti-tracking-train-labels" / "label_02"
    if not real.is_dir():
        pytest.skip("real KITTI labels not present")
    for path in sorted(real.glob("*.txt")):
        kitti.check_label_types(kitti.read_tracking(path), path)  # raises on an unknown type


def test_evaluate_refuses_an_unknown_label_type(root, tmp_path, capsys):
    out = tmp_path / "res"
    assert run_cli(capsys, "track", "--data", root, "--out", out, "--quiet",
                   "--tracker", "ab3dmot")[0] == 0
    labels = kitti.label_path(root, "0000")
    _edit_line(labels, 2, 2, "Caar")
    code, _, err = run_cli(capsys, "evaluate", "--data", root, "--results", out, "--no-plot")
    assert_one_line_error(code, err, f"{labels}:2", "unknown object type 'Caar'")


@pytest.mark.parametrize("frame, message", [("-4", "frame must be >= 0"),
                                            ("500", "frame 500 is outside sequence 0000")])
def test_detection_frames_outside_the_sequence(frame, message, root, tmp_path, capsys):
    dets = kitti.detection_path(root, "pointrcnn_Car_val", "0000")
    _edit_line(dets, 3, 0, frame, sep=",")
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", tmp_path / "o", "--quiet",
                           "--tracker", "ab3dmot")
    assert_one_line_error(code, err, f"{dets}:3", message)


def test_a_label_frame_beyond_the_sequence_is_blamed_on_the_label_file(root):
    labels = kitti.label_path(root, "0000")
    _edit_line(labels, 5, 0, "40")  # 6 scans, 6 oxts lines
    with pytest.raises(KittiFormatError, match=rf"{labels}:5: frame 40 is beyond the "
                                               r"sequence's 6 frames"):
        kitti.KittiSequence(root, "0000", load_points=False)
    # a short oxts file is still the oxts file's fault
    oxts = kitti.oxts_path(root, "0000")
    _edit_line(labels, 5, 0, "1")
    oxts.write_text("".join(oxts.read_text().splitlines(keepends=True)[:3]))
    with pytest.raises(KittiFormatError, match=rf"{oxts}: oxts has 3 lines"):
        kitti.KittiSequence(root, "0000", load_points=False)


@pytest.mark.parametrize("track_id, ok", [("-3", False), ("-2", False), ("-1", True),
                                          ("0", True)])
def test_result_ids_below_minus_one_are_refused(track_id, ok, tmp_path):
    rows = "0 {} Car 0 0 0 0 0 10 10 1.5 1.6 4 1 1.6 10 0 0.9\n"
    path = tmp_path / "0000.txt"
    path.write_text(rows.format(1) + rows.format(track_id))
    if ok:
        assert kitti.read_tracking(path).track_id.tolist() == [1, int(track_id)]
    else:
        with pytest.raises(KittiFormatError, match=rf"{path}:2: track_id must be >= 0"):
            kitti.read_tracking(path)


@pytest.mark.parametrize("entry", ["../../etc", "/etc/passwd", "0001/..", ".", "a b"])
def test_split_entries_must_be_sequence_ids(entry, root, tmp_path, capsys):
    split = kitti.split_path(root, "val")
    split.write_text(f"0000\n{entry}\n")
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", tmp_path / "o", "--quiet",
                           "--tracker", "ab3dmot")
    line = 2
    needle = "is not a sequence id" if " " not in entry else "expected one sequence id"
    assert_one_line_error(code, err, f"{split}:{line}", needle)


@pytest.mark.parametrize("entry", ["0001", "1", "seq_a", "2011-09-26"])
def test_split_entries_that_are_ids_are_kept(entry, tmp_path):
    split = tmp_path / "s.txt"
    split.write_text(f"# comment\n{entry}\n")
    assert kitti.read_split_file(split) == [kitti.normalise_sequence(entry)]
