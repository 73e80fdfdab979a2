"""`flowmot evaluate` refuses result and label rows that would crash it or silently change
its numbers, with one line naming the file and line."""

from __future__ import annotations

import shutil

import pytest

from flowmot import kitti
from tests.reliability.conftest import assert_one_line_error, run_cli


@pytest.fixture
def case(track_root, tmp_path):
    """A copy of the tiny root and results that are its labels with a score column."""
    root = tmp_path / "root"
    shutil.copytree(track_root, root)
    results = tmp_path / "results"
    lines = kitti.label_path(root, "0000").read_text().splitlines()
    data = kitti.results_path(results, "0000")
    data.parent.mkdir(parents=True)
    data.write_text("".join(f"{line} 0.9\n" for line in lines if "DontCare" not in line))
    return root, results


def _edit(path, line_number, column, value):
    lines = path.read_text().splitlines()
    tokens = lines[line_number - 1].split(" ")
    tokens[column] = value
    lines[line_number - 1] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")


def _evaluate(capsys, root, results, tmp_path, *extra):
    return run_cli(capsys, "evaluate", "--data", root, "--results", results, "--no-plot",
                   "--no-hota", "--out", tmp_path / "eval", *extra)


def test_the_clean_case_evaluates(case, capsys, tmp_path):
    code, out, err = _evaluate(capsys, *case, tmp_path)
    assert code == 0, err
    assert "Car" in out


def test_a_track_id_beyond_int64_is_refused(case, capsys, tmp_path):
    root, results = case
    data = kitti.results_path(results, "0000")
    _edit(data, 2, 1, "99999999999999999999")
    code, _, err = _evaluate(capsys, root, results, tmp_path)
    assert_one_line_error(code, err, f"{data}:2", "64-bit")


def test_a_result_row_of_an_unknown_type_is_refused(case, capsys, tmp_path):
    root, results = case
    data = kitti.results_path(results, "0000")
    _edit(data, 3, 2, "Bus")
    code, _, err = _evaluate(capsys, root, results, tmp_path)
    assert_one_line_error(code, err, f"{data}:3", "'Bus'")


def test_an_inverted_2d_box_is_refused_under_the_2d_metric(case, capsys, tmp_path):
    root, results = case
    data = kitti.results_path(results, "0000")
    tokens = data.read_text().splitlines()[0].split(" ")
    _edit(data, 1, 6, tokens[8])  # x1 := x2
    _edit(data, 1, 8, tokens[6])  # x2 := x1
    code, _, err = _evaluate(capsys, root, results, tmp_path, "--metric", "2d")
    assert_one_line_error(code, err, f"{data}:1", "inverted")


def test_a_label_a_billion_metres_away_is_refused(case, capsys, tmp_path):
    root, results = case
    labels = kitti.label_path(root, "0000")
    number = next(i for i, line in enumerate(labels.read_text().splitlines(), 1)
                  if "DontCare" not in line)
    _edit(labels, number, 13, "1e9")
    code, _, err = _evaluate(capsys, root, results, tmp_path)
    assert_one_line_error(code, err, f"{labels}:{number}", "beyond")
