"""flowmot.scan_stats against analytic scans, and the real KITTI sample as the reference."""

from pathlib import Path

import numpy as np
import pytest

from flowmot import scan_stats as ss
from flowmot.cli import main
from flowmot.errors import InputError, KittiFormatError

REAL = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
        / "kitti-raw-2011_09_26-sample")


def _plane_scan(height=1.7, pitch_deg=1.0, n=40_000, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.uniform(3, 40, n)
    az = rng.uniform(-np.pi, np.pi, n)
    x, y = r * np.cos(az), r * np.sin(az)
    z = -height + np.tan(np.radians(pitch_deg)) * x
    return np.column_stack([x, y, z, np.full(n, 0.3)]).astype(np.float32)


def test_ground_plane_recovered():
    fit = ss.fit_ground(_plane_scan(1.7, 1.0))
    assert fit.mask.all()
    assert fit.height == pytest.approx(1.7 * np.cos(np.radians(1.0)), abs=1e-3)
    assert fit.tilt_deg == pytest.approx(1.0, abs=1e-3)


def test_wall_thickness_is_its_sd():
    rng = np.random.default_rng(1)  # wall mid-voxel: a voxel face would halve the patch
    n = 20_000
    wall = np.column_stack([10.5 + rng.normal(0, 0.03, n), rng.uniform(-5, 5, n),
                            rng.uniform(-1.0, 2.0, n)])
    t = ss.surface_thickness(wall)
    assert len(t) > 20
    assert np.median(t) == pytest.approx(0.03, rel=0.1)


def test_rings_from_kitti_order_and_from_elevation():
    elev = np.linspace(2.0, -24.0, 64)
    az = np.linspace(0.5, 0.5 + 2 * np.pi, 500, endpoint=False)
    az = (az + np.pi) % (2 * np.pi) - np.pi  # each laser's sweep starts at 0.5 rad
    rows = []
    for e in elev:  # stored laser by laser, as KITTI
        d = 20.0
        rows.append(np.column_stack([d * np.cos(az), d * np.sin(az),
                                     np.full_like(az, d * np.tan(np.radians(e))),
                                     np.zeros_like(az)]))
    pts = np.concatenate(rows).astype(np.float32)
    truth = np.repeat(np.arange(64), len(az))
    assert np.array_equal(ss.rings_of(pts), truth)
    shuffled = np.random.default_rng(0).permutation(len(pts))  # no order: elevation peaks
    assert np.array_equal(ss.rings_of(pts[shuffled]), truth[shuffled])


def test_scan_files_finds_every_layout(tmp_path):
    pts = _plane_scan(n=10)
    for folder in ("raw/velodyne_points/data", "track/velodyne/0003", "sim/training/velodyne/0000",
                   "plain"):
        (tmp_path / folder).mkdir(parents=True)
        pts.tofile(tmp_path / folder / "000001.bin")
        pts.tofile(tmp_path / folder / "000000.bin")
    for root in ("raw", "track", "sim", "plain"):
        files = ss.scan_files(tmp_path / root)
        assert [f.name for f in files] == ["000000.bin", "000001.bin"]
    assert len(ss.pick_evenly(list(range(40)), 4)) == 4


def test_bad_input(tmp_path, capsys):
    with pytest.raises(InputError, match="no .bin scans"):
        ss.scan_files(tmp_path)
    (tmp_path / "000000.bin").write_bytes(b"\0" * 20)
    with pytest.raises(KittiFormatError, match="000000.bin"):
        ss.summarise(tmp_path)
    nan = np.full((3, 4), np.nan, np.float32)
    nan.tofile(tmp_path / "000000.bin")
    assert main(["scan-stats", "--data", str(tmp_path), "--no-progress"]) == 2
    assert "000000.bin" in capsys.readouterr().err
    assert main(["scan-stats", "--data", str(tmp_path / "none"), "--no-progress"]) == 2
    capsys.readouterr()
    assert main(["scan-stats", "--data", str(tmp_path), "--max-scans", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--max-scans" in err and ">= 0" in err and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(not REAL.is_dir(), reason="real KITTI sample not present")
def test_real_sample_reference(tmp_path):
    out = tmp_path / "real.json"
    png = tmp_path / "cmp.png"
    assert main(["scan-stats", "--data", str(REAL), "--data", str(REAL), "--max-scans", "4",
                 "--json", str(out), "--plot", str(png), "--no-progress"]) == 0
    import json

    s = json.loads(out.read_text())["kitti-raw-2011_09_26-sample"]
    assert s["scans"] == 4
    assert 100_000 < s["points"] < 125_000  # KITTI's "~100-125k points"
    assert 75.0 < s["max_range"] <= 80.5
    assert 1.65 < s["ground_height"] < 1.85  # KITTI's LiDAR sits 1.73 m up
    assert png.stat().st_size > 10_000


@pytest.mark.skipif(not REAL.is_dir(), reason="real KITTI sample not present")
def test_hdl64e_preset_elevations_match_the_real_lasers():
    from flowmot.kitti.velodyne import read_velodyne
    from lidar_sim import get_lidar_spec

    pts = read_velodyne(sorted((REAL / "velodyne_points" / "data").glob("*.bin"))[0])
    ring = ss.rings_of(pts)
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    med = np.array([np.median(el[ring == k]) for k in range(64)])
    table = np.array(get_lidar_spec("hdl64e").elevations_deg)
    assert np.abs(med - table).max() < 0.1
