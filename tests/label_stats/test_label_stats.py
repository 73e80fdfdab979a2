"""flowmot.label_stats on hand-built label files with known statistics, and KITTI's train
labels as the reference (the figures the simulated scenes are calibrated against)."""

import json
from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti
from flowmot import label_stats as ls
from flowmot.cli import main

KITTI = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
         / "kitti-tracking-train-labels")


def _row(frame, tid, kind, x, z, occluded=0, truncated=0, dims=(1.5, 1.6, 3.9)):
    h, w, length = dims
    return (f"{frame} {tid} {kind} {truncated} {occluded} 0.0 100 100 200 200 "
            f"{h} {w} {length} {x} 1.6 {z} 0.0")


def _write(folder: Path, name: str, lines: list[str], crlf: bool = False) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_bytes(("\r\n" if crlf else "\n").join(lines).encode() + b"\n")
    return path


@pytest.fixture
def hand_root(tmp_path):
    """Two sequences: a car driving away 0.5 m a frame (x 3, z 4 -> range 5 first), a car
    at range 10 occluded in one frame, a pedestrian in one frame only, DontCare rows."""
    seq0 = [_row(f, 0, "Car", 3.0, 4.0 + 0.5 * f) for f in range(4)]
    seq0 += [_row(f, 1, "Car", 0.0, 10.0, occluded=int(f == 2)) for f in range(4)]
    seq0 += ["1 -1 DontCare -1 -1 -10 0 0 5 5 -1 -1 -1 -1000 -1000 -1000 -10"]
    seq1 = [_row(5, 3, "Pedestrian", 0.0, 8.0, truncated=1, dims=(1.7, 0.6, 0.8)),
            _row(6, 4, "Car", 6.0, 8.0)]  # frames 5 and 6 labelled; 0-4 empty
    _write(tmp_path / "training" / "label_02", "0000.txt", seq0, crlf=True)
    _write(tmp_path / "training" / "label_02", "0001.txt", seq1)
    return tmp_path


def test_hand_built_statistics(hand_root):
    out = ls.summarise(hand_root)
    assert out["frames"] == 4 + 2  # labelled frames, DontCare-only or empty frames not counted
    car = out["categories"]["Car"]
    assert car["objects"] == 9 and car["tracks"] == 3
    assert car["objects_per_frame"] == pytest.approx(9 / 6)
    ranges = [5.0, *np.hypot(3.0, 4.0 + 0.5 * np.arange(1, 4)), 10, 10, 10, 10, 10.0]
    assert car["range"]["median"] == pytest.approx(np.median(ranges))
    assert car["range"]["p90"] == pytest.approx(np.percentile(ranges, 90))
    # steps: 3 of 0.5 m (track 0), 3 of 0 m (track 1); track 4 has one row
    assert car["relative_step"]["count"] == 6
    assert car["relative_step"]["median"] == pytest.approx(0.25)
    assert car["occluded_shares"][:2] == pytest.approx([8 / 9, 1 / 9])
    assert car["track_length"]["median"] == 4
    assert car["static_share"] is None  # no poses
    ped = out["categories"]["Pedestrian"]
    assert ped["objects"] == 1 and ped["truncated_shares"] == pytest.approx([0, 1, 0])
    assert ped["relative_step"]["median"] is None  # one frame: no step
    assert out["categories"]["Cyclist"]["objects"] == 0
    assert sum(car["range"]["hist"]) == 9
    assert out["ego_speed"] is None


def test_static_share_and_ego_speed_from_poses(tmp_path):
    """Ego drives +x (LiDAR forward) at 1 m a frame (10 m/s at 10 Hz); a parked car stays
    put in the world, so in the camera frame its z falls 1 m a frame; a second car keeps
    pace with the ego (static relative to the sensor, moving in the world)."""
    calib = kitti.default_calib()
    frames = 5
    poses_lidar = np.tile(np.eye(4), (frames, 1, 1))
    poses_lidar[:, 0, 3] = np.arange(frames)
    imu = kitti.lidar_poses_to_imu_poses(poses_lidar, calib)
    kitti.write_oxts(tmp_path / "training" / "oxts" / "0000.txt",
                     kitti.poses_to_oxts(imu, (49.0, 8.4, 110.0), hz=10.0))
    kitti.write_calib(tmp_path / "training" / "calib" / "0000.txt", calib)
    lines = [_row(f, 0, "Car", 2.0, 20.0 - f) for f in range(frames)]
    lines += [_row(f, 1, "Car", -3.0, 15.0) for f in range(frames)]
    _write(tmp_path / "training" / "label_02", "0000.txt", lines)
    out = ls.summarise(tmp_path)
    car = out["categories"]["Car"]
    assert car["static_share"] == pytest.approx(0.5)  # 4 static steps of 8
    assert car["relative_step"]["median"] == pytest.approx(0.5)  # 1 m and 0 m
    assert out["ego_speed"]["median"] == pytest.approx(10.0, rel=1e-6)
    assert out["ego_speed"]["stopped_share"] == 0.0


def test_cli_json_table_and_plot(hand_root, tmp_path, capsys):
    js, png = tmp_path / "s.json", tmp_path / "s.png"
    assert main(["label-stats", "--data", str(hand_root), "--data", str(hand_root / "training"
                 / "label_02"), "--name", "a", "--name", "b", "--json", str(js),
                 "--plot", str(png), "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "| Car: objects per frame | 1.50 | 1.50 |" in table
    data = json.loads(js.read_text())
    assert set(data) == {"a", "b"} and data["a"]["categories"] == data["b"]["categories"]
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("lines, line, reason", [
    ([], 1, "empty label file"),
    ([_row(0, 0, "Car", 0, 5), "1 0 Car 0 0 0.0 1 2 3"], 2, "expected 17 or 18 columns"),
    ([_row(0, 0, "Car", 0, 5), _row(1, 0, "car", 0, 5)], 2, "unknown object type"),
    ([_row(0, 0, "Car", 0, 5), _row(0, 0, "Car", 1, 6)], 2, "twice in one frame"),
    ([_row(0, 0, "Car", 0, 5, dims=(1, 0, 3))], 1, "must be positive"),
    ([_row(0, 0, "Car", 0, 5) + " 0.9"], 1, "a results file"),
])
def test_bad_label_file_names_file_and_line(tmp_path, capsys, lines, line, reason):
    path = _write(tmp_path / "label_02", "0007.txt", lines)
    assert main(["label-stats", "--data", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{path}:{line}:" in err and reason in err


def test_bad_flags(hand_root, capsys):
    assert main(["label-stats", "--data", str(hand_root), "--category", "Bus"]) == 2
    assert "--category" in capsys.readouterr().err
    assert main(["label-stats", "--data", str(hand_root / "nothing")]) == 2


@pytest.mark.skipif(not KITTI.is_dir(), reason="KITTI train labels not in ../shared/data")
def test_kitti_train_reference_figures():
    """The train labels' figures as counted independently (plain loops over the files)."""
    out = ls.summarise(KITTI)
    car = out["categories"]["Car"]
    counts, frames, ranges = 0, 0, []
    for f in sorted((KITTI / "label_02").glob("*.txt")):
        rows = [t.split() for t in f.read_text().splitlines() if t.strip()]
        real = [r for r in rows if r[2] != "DontCare"]
        frames += len({r[0] for r in real})
        cars = [r for r in real if r[2] == "Car"]
        counts += len(cars)
        ranges += [float(np.hypot(float(r[13]), float(r[15]))) for r in cars]
    assert car["objects_per_frame"] == pytest.approx(counts / frames)
    assert car["range"]["median"] == pytest.approx(np.median(ranges))
    assert car["objects_per_frame"] == pytest.approx(4.49, abs=0.005)
    assert car["range"]["median"] == pytest.approx(29.3, abs=0.05)
    assert car["relative_step"]["median"] == pytest.approx(0.72, abs=0.005)
    assert car["occluded_shares"][0] == pytest.approx(0.47, abs=0.005)
    assert out["categories"]["Pedestrian"]["range"]["median"] == pytest.approx(14.8, abs=0.05)
