"""FlowMOT without usable LiDAR: refused unless --allow-missing-lidar, and a fallback share
above a few percent is printed."""

from __future__ import annotations

import json
import shutil

import pytest

from flowmot import kitti
from tests.reliability.conftest import assert_one_line_error, run_cli


def _damage(root, how):
    """Break the scans of sequence 0000 one way; returns the path the error must name."""
    folder = kitti.velodyne_dir(root, "0000")
    if how == "no velodyne folder":
        shutil.rmtree(folder)
        return folder, "velodyne folder not found"
    path = kitti.velodyne_path(root, "0000", 2)
    if how == "missing .bin":
        path.unlink()
        return path, "velodyne file not found"
    if how == "0-byte .bin":
        path.write_bytes(b"")
        return path, "0 bytes"
    # the same scan twice: frame 2 is a copy of frame 1 (a stuck sensor or a copying slip)
    shutil.copyfile(kitti.velodyne_path(root, "0000", 1), path)
    return path, "same scan as the previous kept frame"


CASES = ["no velodyne folder", "missing .bin", "0-byte .bin", "same .bin twice"]


@pytest.fixture
def damaged(track_root, tmp_path, request):
    root = tmp_path / "root"
    shutil.copytree(track_root, root)
    return root, *_damage(root, request.param)


@pytest.mark.parametrize("damaged", CASES, indirect=True)
def test_flowmot_refuses_frames_without_a_usable_scan(damaged, tmp_path, capsys):
    root, path, what = damaged
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", out, "--quiet",
                           "--flow", "nn", "--no-cache")
    assert_one_line_error(code, err, str(path), what, "--allow-missing-lidar")
    assert not out.exists()


@pytest.mark.parametrize("damaged", CASES, indirect=True)
def test_allow_missing_lidar_goes_on_and_says_how_much_fell_back(damaged, tmp_path, capsys):
    root, path, what = damaged
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", out, "--quiet",
                           "--flow", "nn", "--no-cache", "--allow-missing-lidar")
    assert code == 0, err
    summary = json.loads((out / "run.json").read_text())["sequences"]["0000"]
    missing = list(range(6)) if what == "velodyne folder not found" else [2]
    assert summary["missing_velodyne"] == missing
    by_flow, by_fallback = summary["predictions_from_flow"], summary["predictions_by_fallback"]
    share = by_fallback / (by_flow + by_fallback)
    assert share > 0.05  # one frame in six (or all) without flow is well above a few percent
    warning = [line for line in err.splitlines() if "warning:" in line and "fallback" in line]
    assert len(warning) == 1 and f"{100 * share:.1f}%" in warning[0], err


def test_ab3dmot_needs_no_scans(track_root, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(track_root, root)
    _damage(root, "no velodyne folder")
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", tmp_path / "out",
                           "--quiet", "--tracker", "ab3dmot")
    assert code == 0 and "warning" not in err, err


def test_intact_scans_print_no_fallback_warning(track_root, tmp_path, capsys):
    code, _, err = run_cli(capsys, "track", "--data", track_root, "--out", tmp_path / "out",
                           "--quiet", "--flow", "nn", "--no-cache")
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["sequences"]["0000"]
    share = summary["predictions_by_fallback"] / max(
        1, summary["predictions_by_fallback"] + summary["predictions_from_flow"])
    assert code == 0 and share <= 0.05 and "fallback" not in err, (share, err)
