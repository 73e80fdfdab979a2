"""`flowmot scan-stats` averages only real scans, never prints its starting guess of the
ground as measured, and refuses intensities and ray counts that make no sense."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowmot import scan_stats
from tests.reliability.conftest import assert_one_line_error, run_cli


def _ground_scan(n=20_000, height=1.6, seed=0):
    """A flat ground ``height`` below the sensor, 3-40 m around it, intensity 0.3."""
    rng = np.random.default_rng(seed)
    r, az = rng.uniform(3, 40, n), rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([r * np.cos(az), r * np.sin(az), np.full(n, -height),
                            np.full(n, 0.3)]).astype(np.float32)


def _stats(capsys, folder, tmp_path, *extra):
    out = tmp_path / "stats.json"
    code, stdout, err = run_cli(capsys, "scan-stats", "--data", folder, "--json", out,
                                "--no-progress", *extra)
    return code, stdout, err, (json.loads(out.read_text())[folder.name] if code == 0 else None)


def test_empty_and_one_point_files_are_skipped_not_averaged(tmp_path, capsys):
    folder = tmp_path / "scans"
    folder.mkdir()
    _ground_scan().tofile(folder / "000000.bin")
    (folder / "000001.bin").write_bytes(b"")
    _ground_scan(n=1).tofile(folder / "000002.bin")
    code, stdout, err, summary = _stats(capsys, folder, tmp_path)
    assert code == 0, err
    assert summary["scans"] == 1 and summary["skipped_scans"] == 2
    assert summary["points"] == 20_000  # not (20000 + 0 + 1) / 3
    assert summary["ground_height"] == pytest.approx(1.6, abs=1e-6)
    assert "2 of 3 scans skipped" in err and "000001.bin" in err


def test_a_folder_of_no_real_scan_is_refused(tmp_path, capsys):
    folder = tmp_path / "scans"
    folder.mkdir()
    (folder / "000000.bin").write_bytes(b"")
    _ground_scan(n=1).tofile(folder / "000001.bin")
    code, stdout, err, _ = _stats(capsys, folder, tmp_path)
    assert_one_line_error(code, err, str(folder), "nothing to summarise")
    assert "1.730" not in stdout


def test_a_scan_without_a_floor_has_no_ground_height():
    rng = np.random.default_rng(1)
    sky = np.column_stack([rng.uniform(5, 30, (500, 2)), rng.uniform(2, 8, 500),
                           np.full(500, 0.5)]).astype(np.float32)  # all above the sensor
    stats = scan_stats.scan_statistics(sky)
    assert np.isnan(stats["ground_height"]) and np.isnan(stats["ground_share"])
    assert "-" in scan_stats.format_table([scan_stats.aggregate([stats])], ["sky"]).split(
        "ground plane height [m] |")[1].splitlines()[0]


def test_intensities_beyond_one_are_refused(tmp_path, capsys):
    folder = tmp_path / "scans"
    folder.mkdir()
    scan = _ground_scan()
    scan[10, 3] = 255.0
    scan.tofile(folder / "000000.bin")
    code, _, err, _ = _stats(capsys, folder, tmp_path)
    assert_one_line_error(code, err, str(folder / "000000.bin"), "255", "[0, 1]")


def test_rays_per_scan_below_the_points_is_refused(tmp_path, capsys):
    folder = tmp_path / "scans"
    folder.mkdir()
    _ground_scan().tofile(folder / "000000.bin")
    code, stdout, err, _ = _stats(capsys, folder, tmp_path, "--rays-per-scan", "1")
    assert_one_line_error(code, err, "--rays-per-scan 1", "20000 points")
    assert "-23" not in stdout
