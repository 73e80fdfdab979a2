"""Non-finite or absurd numbers in input files: one line naming the file (and key or row),
exit 2, never a LinAlgError or a KD-tree traceback."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from flowmot import kitti
from flowmot.errors import KittiFormatError
from flowmot.flow.data import load_pair
from tests.reliability.conftest import TINY_TRAIN, assert_one_line_error, run_cli


def _poisoned_flow_root(flow_root, tmp_path, key, value):
    root = tmp_path / "flow"
    shutil.copytree(flow_root, root)
    target = root / "scene_flow" / "0000" / "000000.npz"
    with np.load(target) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[key] = arrays[key].copy()
    arrays[key][7, 1] = value
    np.savez(target, **arrays)
    # the val split must see it too: make both splits hold sequence 0000
    (root / "splits" / "val.txt").write_text("0000\n")
    (root / "splits" / "train.txt").write_text("0000\n")
    return root, target


@pytest.mark.parametrize("value", [np.nan, np.inf, 3e38])
@pytest.mark.parametrize("key", ["flow", "pos1", "pos2"])
def test_load_pair_refuses_non_finite_or_huge(key, value, flow_root, tmp_path):
    _, target = _poisoned_flow_root(flow_root, tmp_path, key, value)
    with pytest.raises(KittiFormatError, match=rf"{target}: key '{key}': row 7 "):
        load_pair(target)


@pytest.mark.parametrize("command", ["eval-flow", "train-flow"])
@pytest.mark.parametrize("key", ["flow", "pos1", "pos2"])
def test_flow_commands_name_the_file_and_key(command, key, flow_root, tmp_path, capsys):
    root, target = _poisoned_flow_root(flow_root, tmp_path, key, np.nan)
    argv = {"eval-flow": ["eval-flow", "--data", root, "--split", "val", "--estimator", "nn",
                          "--no-progress"],
            "train-flow": ["train-flow", "--data", root, "--out", tmp_path / "m.pt",
                           "--epochs", "1", *TINY_TRAIN]}[command]
    code, _, err = run_cli(capsys, *argv)
    assert_one_line_error(code, err, str(target), f"key '{key}'", "not finite")
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("value", [3e38, -2e4, np.inf])
def test_read_velodyne_refuses_coordinates_no_lidar_measures(value, tmp_path):
    points = np.zeros((20, 4), np.float32)
    points[11, 2] = value
    path = tmp_path / "000000.bin"
    points.tofile(path)
    with pytest.raises(KittiFormatError, match=rf"{path}: point 11 "):
        kitti.read_velodyne(path)


def test_read_velodyne_keeps_a_real_range_scan(tmp_path):
    points = np.array([[120.0, -80.0, 3.0, 0.5], [-9999.0, 0.0, 0.0, 0.0]], np.float32)
    path = tmp_path / "ok.bin"
    points.tofile(path)
    np.testing.assert_array_equal(kitti.read_velodyne(path), points)


@pytest.mark.parametrize("flow", ["nn", "flownet3d"])
def test_track_names_a_scan_with_huge_coordinates(flow, track_root, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(track_root, root)
    bad = kitti.velodyne_path(root, "0000", 3)
    points = np.fromfile(bad, "<f4").reshape(-1, 4)
    points[:5, :3] = 3e38
    points.tofile(bad)
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", tmp_path / "out",
                           "--quiet", "--flow", flow, "--no-cache")
    assert_one_line_error(code, err, str(bad), "point 0", "beyond")
    assert not (tmp_path / "out").exists()
