"""Label-free checks and the KITTI raw reader, on the shared real sample (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flowmot.errors import InputError
from flowmot.flow.estimators import make_estimator
from flowmot.kitti.raw import RawDrive, is_raw_drive
from flowmot.kitti.velodyne import write_velodyne

SAMPLE = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
          / "kitti-raw-2011_09_26-sample")
needs_sample = pytest.mark.skipif(not is_raw_drive(SAMPLE), reason="no shared KITTI raw sample")


def test_raw_drive_reads_a_drive_folder(tmp_path):
    folder = tmp_path / "drive" / "velodyne_points" / "data"
    folder.mkdir(parents=True)
    pts = np.random.default_rng(0).normal(size=(50, 4)).astype(np.float32)
    for fid in (7, 5, 6, 9):
        write_velodyne(folder / f"{fid:010d}.bin", pts + fid)
    drive = RawDrive(tmp_path / "drive")
    assert len(drive) == 4 and drive.frame_ids == [5, 6, 7, 9]
    np.testing.assert_array_equal(drive.points(1), pts + 6)
    assert drive.consecutive_pairs() == [(0, 1), (1, 2)]  # 7 -> 9 is a gap
    assert drive.oxts() is None and drive.calib() is None
    (folder / "notanumber.bin").write_bytes(b"")
    with pytest.raises(InputError, match="frame number"):
        RawDrive(tmp_path / "drive")
    with pytest.raises(InputError, match="not a KITTI raw drive"):
        RawDrive(tmp_path)


@needs_sample
def test_raw_drive_reads_the_shared_sample():
    drive = RawDrive(SAMPLE)
    assert len(drive) == 40 and drive.frame_ids[0] == 18 and drive.frame_ids[-1] == 57
    assert drive.points(0).shape[1] == 4 and len(drive.consecutive_pairs()) == 39
    assert drive.calib() is not None  # the tracking-layout calib.txt


@needs_sample
def test_label_free_checks_on_the_real_sample():
    """The zero baseline's figures follow from the registration alone; icp must beat it."""
    from flowmot.flow.realcheck import evaluate_label_free

    drive = RawDrive(SAMPLE)
    zero = evaluate_label_free(make_estimator("zero"), drive, max_pairs=3, identity_scans=1,
                               progress=False)
    assert zero["pairs"] == 3 and zero["identity_mean"] == 0.0
    # the ego drives ~0.19 m a frame at the start: zero flow is off by about that much
    steps = [p["ego_step"] for p in zero["per_pair"]]
    assert all(0.12 < s < 0.25 for s in steps)
    assert 0.1 < zero["median"] < 0.3 and zero["within_0.1"] < 0.5
    icp = evaluate_label_free(make_estimator("icp"), drive, max_pairs=3, identity_scans=1,
                              progress=False)
    assert icp["median"] < 0.05 and icp["within_0.1"] > 0.9
    assert icp["identity_mean"] <= 0.03 and icp["identity_resampled_mean"] <= 0.03


@needs_sample
def test_default_flownet3d_holds_on_the_real_sample():
    """The shipped (ego-compensated) FlowNet3D agrees with the registered ego motion on
    real KITTI pairs (the uncompensated checkpoint is off by a median 0.72 m there)."""
    from flowmot.flow.checkpoint import UNCOMPENSATED
    from flowmot.flow.realcheck import evaluate_label_free

    drive, memo = RawDrive(SAMPLE), {}
    new = evaluate_label_free(make_estimator("flownet3d"), drive, max_pairs=3,
                              identity_scans=1, progress=False, memo=memo)
    old = evaluate_label_free(make_estimator("flownet3d", UNCOMPENSATED), drive, max_pairs=3,
                              identity_scans=1, progress=False, memo=memo)
    assert new["pairs"] == 3 and new["median"] < 0.06 and new["within_0.1"] > 0.85
    assert old["median"] > 0.3  # the speed prior the new checkpoint was trained out of
    assert new["identity_resampled_mean"] < 0.05


def test_eval_flow_cli_on_a_raw_drive(tmp_path, capsys):
    from flowmot.cli import main

    folder = tmp_path / "d" / "velodyne_points" / "data"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for fid in range(3):
        write_velodyne(folder / f"{fid:010d}.bin", rng.normal(size=(1500, 4)).astype(np.float32))
    assert main(["eval-flow", "--data", str(tmp_path / "d"), "--estimator", "zero",
                 "--no-progress", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "raw drive" in out and "identity" in out and (tmp_path / "r.json").is_file()
