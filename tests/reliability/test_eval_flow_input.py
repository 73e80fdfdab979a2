"""`eval-flow` on a KITTI raw drive and `track` with scans that hold no motion: one scan,
tiny scans, a repeated scan are refused or left out by name, never scored as real pairs."""

from __future__ import annotations

import json
import shutil

import numpy as np

from flowmot import kitti
from flowmot.kitti.velodyne import write_velodyne
from tests.flow.test_icp import _pose, _scene
from tests.reliability.conftest import assert_one_line_error, run_cli


def _drive(tmp_path, scans: list[np.ndarray], first: int = 18):
    """A raw drive folder holding ``scans`` as consecutive frames from ``first``."""
    folder = tmp_path / "drive" / "velodyne_points" / "data"
    folder.mkdir(parents=True)
    for k, xyz in enumerate(scans):
        pts = np.c_[np.asarray(xyz, np.float32)[:, :3], np.zeros(len(xyz), np.float32)]
        write_velodyne(folder / f"{first + k:010d}.bin", pts)
    return tmp_path / "drive", folder


def _street(k: int) -> np.ndarray:
    """Frame ``k`` of a static street driven at 1 m a frame (>= 1000 points, registrable)."""
    return _scene(_pose(0, -float(k), 0), np.zeros(3), seed=k)[1]


def _eval_flow(capsys, drive, tmp_path):
    out = tmp_path / "metrics.json"
    code, stdout, err = run_cli(capsys, "eval-flow", "--data", drive, "--estimator", "zero",
                                "--no-progress", "--json", out)
    return code, err, (json.loads(out.read_text()) if out.exists() else None)


def test_one_scan_is_refused_not_scored_as_nan(tmp_path, capsys):
    drive, _ = _drive(tmp_path, [_street(0)])
    code, err, res = _eval_flow(capsys, drive, tmp_path)
    assert_one_line_error(code, err, str(drive), "no usable pair of consecutive scans")
    assert res is None


def test_only_one_point_scans_are_refused(tmp_path, capsys):
    drive, folder = _drive(tmp_path, [np.array([[5.0, 1.0, 0.5]]) + k for k in range(3)])
    code, err, res = _eval_flow(capsys, drive, tmp_path)
    assert_one_line_error(code, err, str(drive), "no usable pair")
    assert f"{folder / '0000000018.bin'}: holds 1 points" in err
    assert res is None


def test_a_repeated_scan_is_not_a_pair(tmp_path, capsys):
    a, b, c = _street(0), _street(1), _street(2)
    drive, folder = _drive(tmp_path, [a, b, b, c])  # frame 20 is a copy of frame 19
    code, err, res = _eval_flow(capsys, drive, tmp_path)
    assert code == 0, err
    assert f"{folder / '0000000020.bin'}: holds the same scan as the previous frame" in err
    # 18 -> 19 is the only pair with motion in it (20 -> 21 spans two frames of travel)
    assert res["pairs"] == 1 and [p["frames"] for p in res["per_pair"]] == [[18, 19]]
    assert res["skipped_scans"][0]["file"] == str(folder / "0000000020.bin")
    # zero flow against a 1 m ego step: the registered reference is not a no-motion one
    assert res["median"] > 0.5


def test_a_one_point_scan_stays_out_of_the_identity_test(tmp_path, capsys):
    drive, folder = _drive(tmp_path, [_street(0), _street(1), np.array([[5.0, 1.0, 0.5]])])
    code, err, res = _eval_flow(capsys, drive, tmp_path)
    assert code == 0, err
    assert f"{folder / '0000000020.bin'}: holds 1 points" in err
    assert res["pairs"] == 1 and res["identity_scans"] == 2  # scans 18 and 19, not 20


def test_track_with_nn_warns_of_a_one_point_scan(track_root, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(track_root, root)
    path = kitti.velodyne_path(root, "0000", 2)
    write_velodyne(path, np.array([[8.0, 0.5, -0.5, 0.3]], np.float32))
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", tmp_path / "out",
                           "--quiet", "--flow", "nn", "--no-cache")
    assert code == 0, err
    warned = [line for line in err.splitlines() if "warning:" in line and "points" in line]
    assert any("fewer than 10" in line and "zero flow" in line for line in warned), err
