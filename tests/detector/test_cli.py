"""flowmot detect -> detector-stats -> fit-detector on a bare label root, and bad input."""

from __future__ import annotations

import json

import pytest

from flowmot import kitti
from flowmot.cli import main
from flowmot.detector.model import read_model

from .conftest import write_label_root


@pytest.fixture()
def label_root(tmp_path):
    return write_label_root(tmp_path / "labels", n_tracks=6, n_frames=40)


def test_replay_stats_and_fit_from_the_command_line(label_root, tmp_path, capsys):
    out = tmp_path / "replay"
    assert main(["detect", "--data", str(label_root), "--out", str(out), "--no-progress"]) == 0
    path = out / "detection" / "pointrcnn-kitti_Car_all" / "0000.txt"
    first = path.read_bytes()
    assert len(kitti.read_detections(path)) > 0
    main(["detect", "--data", str(label_root), "--out", str(out), "--no-progress"])
    assert path.read_bytes() == first  # seeded: byte-identical
    assert not (label_root / "detection").exists()  # the label root is left alone
    stats_json = tmp_path / "s.json"
    assert main(["detector-stats", "--data", str(label_root), "--detections-root", str(out),
                 "--detections", "pointrcnn-kitti", "--split", "all", "--json",
                 str(stats_json), "--reference"]) == 0
    printed = capsys.readouterr().out
    assert "within tolerance" in printed and "lag-1 autocorrelation" in printed
    stats = json.loads(stats_json.read_text())["Car"]
    assert stats["labels"] == 6 * 40 and stats["frames"] == 40
    assert stats_json.with_suffix(".png").is_file()
    model = tmp_path / "mine.json"
    assert main(["fit-detector", "--data", str(label_root), "--detections-root", str(out),
                 "--detections", "pointrcnn-kitti", "--split", "all", "--category", "Car",
                 "--out", str(model)]) == 0
    fitted = read_model(model)
    assert fitted.name == "mine" and set(fitted.categories) == {"Car"}
    assert main(["detect", "--data", str(label_root), "--out", str(out), "--no-progress",
                 "--detector", str(model)]) == 0
    assert (out / "detection" / "mine_Car_all" / "0000.txt").is_file()


def _fails(argv, capsys, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_bad_detections_and_labels_are_one_line_file_line_errors(label_root, tmp_path, capsys):
    out = tmp_path / "replay"
    main(["detect", "--data", str(label_root), "--out", str(out), "--no-progress"])
    path = out / "detection" / "pointrcnn-kitti_Car_all" / "0000.txt"
    lines = path.read_text().splitlines()
    stats = ["detector-stats", "--data", str(label_root), "--detections-root", str(out),
             "--detections", "pointrcnn-kitti", "--split", "all"]
    fields = lines[2].split(",")
    fields[0] = "400"  # a frame outside the 40-frame sequence
    path.write_text("\n".join(lines[:2] + [",".join(fields)] + lines[3:]) + "\n")
    _fails(stats, capsys, f"{path}:3", "frame 400")
    fields[0], fields[9] = "1", "-4.0"  # negative length
    path.write_text("\n".join(lines[:2] + [",".join(fields)] + lines[3:]) + "\n")
    _fails(stats, capsys, f"{path}:3", "positive")
    fields[9] = "nan"
    path.write_text("\n".join(lines[:2] + [",".join(fields)] + lines[3:]) + "\n")
    _fails(stats, capsys, f"{path}:3")
    label = label_root / "label_02" / "0000.txt"
    rows = label.read_text().splitlines()
    rows[4] = rows[4].replace(" Car ", " Spaceship ")
    label.write_text("\n".join(rows) + "\n")
    _fails(["detect", "--data", str(label_root), "--out", str(out), "--no-progress"], capsys,
           f"{label}:5", "Spaceship")


def test_bad_flags(label_root, tmp_path, capsys):
    _fails(["detect", "--data", str(label_root), "--detector", "pointrcnn-iid", "--out",
            str(tmp_path / "o"), "--no-progress"], capsys, "cannot replay")
    _fails(["detect", "--data", str(label_root), "--detector", "yolo", "--no-progress"], capsys,
           "yolo", "pointrcnn-kitti")
    _fails(["detector-stats", "--data", str(tmp_path), "--detections", "x"], capsys,
           "label_02")
    _fails(["fit-detector", "--data", str(label_root), "--detections", "x", "--out", "m.txt"],
           capsys, "--out")
    (tmp_path / "file").write_text("x")
    _fails(["detector-stats", "--data", str(label_root), "--detections", "x", "--json",
            str(tmp_path / "file" / "s.json")], capsys, "--json")
    _fails(["detect", "--data", str(label_root), "--out", str(tmp_path / "file"),
            "--no-progress"], capsys, "--out")


def test_simulate_accepts_a_model_file_and_files_under_its_name(tmp_path):
    from flowmot.detector.model import write_model

    from .conftest import model_of, simple_model

    write_model(tmp_path / "mine.json", model_of(simple_model(), name="mine"))
    argv = ["simulate", "--out", str(tmp_path / "sim"), "--sequences", "1", "--frames", "3",
            "--lidar", "vlp16", "--detector", str(tmp_path / "mine.json"), "--no-progress"]
    assert main(argv) == 0
    path = tmp_path / "sim" / "detection" / "mine_Car_train" / "0000.txt"
    first = path.read_bytes()
    assert main([*argv[:2], str(tmp_path / "again"), *argv[3:]]) == 0
    assert (tmp_path / "again" / "detection" / "mine_Car_train" / "0000.txt").read_bytes() == first
