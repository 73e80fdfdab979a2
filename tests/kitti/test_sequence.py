"""Splits, seqmaps, frame down-sampling and the sequence reader (fixtures built here)."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.errors import InputError, KittiFormatError
from flowmot.kitti import (
    KITTI_TRAIN_SEQUENCES,
    KITTI_VAL_SEQUENCES,
    Detections,
    KittiSequence,
    SeqmapEntry,
    TrackingRows,
    default_calib,
    downsample_frames,
    keep_every_for_hz,
    oxts_to_lidar_poses,
    poses_to_oxts,
    read_seqmap,
    split_sequences,
    write_calib,
    write_detections,
    write_oxts,
    write_seqmap,
    write_split_file,
    write_tracking,
    write_velodyne,
)
from tests.kitti.conftest import random_boxes_lidar


def make_root(tmp_path, seq="0003", n_frames=6, skip_bins=(), det_frames=(0, 2, 3), oxts=True):
    """A tiny KITTI-layout root: n_frames scans, labels, AB3DMOT detections, oxts."""
    rng = np.random.default_rng(0)
    calib = default_calib()
    training = tmp_path / "training"
    write_calib(training / "calib" / f"{seq}.txt", calib)
    parts = []
    for frame in range(n_frames):
        if frame not in skip_bins:
            points = np.full((10 + frame, 4), frame, dtype=np.float32)
            write_velodyne(training / "velodyne" / seq / f"{frame:06d}.bin", points)
        boxes = random_boxes_lidar(rng, 2)
        parts.append(TrackingRows.from_lidar_boxes(frame, [1, 2], ["Car", "Cyclist"], boxes, calib))
    write_tracking(training / "label_02" / f"{seq}.txt", TrackingRows.concat(parts))
    dets = [
        Detections.from_lidar_boxes(f, "Car", random_boxes_lidar(rng, 3), rng.normal(size=3), calib)
        for f in det_frames
    ]
    write_detections(tmp_path / "detection" / "pointrcnn_Car_val" / f"{seq}.txt",
                     Detections.concat(dets))  # fmt: skip
    if oxts:
        poses = np.tile(np.eye(4), (n_frames, 1, 1))
        poses[:, 0, 3] = np.arange(n_frames) * 1.5
        write_oxts(training / "oxts" / f"{seq}.txt", poses_to_oxts(poses, (49.0, 8.4, 100.0)))
    return tmp_path


def test_standard_split():
    assert KITTI_VAL_SEQUENCES == (
        "0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015", "0016", "0018", "0019",
    )  # fmt: skip
    assert KITTI_TRAIN_SEQUENCES == ("0000", "0002", "0003", "0004", "0005", "0007", "0009",
                                     "0011", "0017", "0020")  # fmt: skip
    assert sorted(KITTI_TRAIN_SEQUENCES + KITTI_VAL_SEQUENCES) == [f"{s:04d}" for s in range(21)]


def test_split_sequences(tmp_path):
    assert split_sequences(tmp_path, "val") == list(KITTI_VAL_SEQUENCES)
    assert split_sequences(tmp_path, "train") == list(KITTI_TRAIN_SEQUENCES)
    with pytest.raises(InputError, match="no sequences"):
        split_sequences(tmp_path, "all")
    with pytest.raises(InputError, match="unknown split 'test'"):
        split_sequences(tmp_path, "test")
    make_root(tmp_path, "0003")
    (tmp_path / "training" / "label_02" / "0042.txt").write_text("")
    assert split_sequences(tmp_path, "all") == ["0003", "0042"]
    write_split_file(tmp_path / "splits" / "val.txt", ["3", 42])
    (tmp_path / "splits" / "train.txt").write_text("# simulated\n0007\n\n0008  # comment\n")
    assert split_sequences(tmp_path, "val") == ["0003", "0042"]
    assert split_sequences(tmp_path, "train") == ["0007", "0008"]
    (tmp_path / "splits" / "bad.txt").write_text("0001\n0002 0003\n")
    with pytest.raises(KittiFormatError, match=r"bad.txt:2: expected one sequence id"):
        split_sequences(tmp_path, "bad")


def test_downsample_frames():
    ids = np.arange(10)
    np.testing.assert_array_equal(downsample_frames(ids), ids)
    np.testing.assert_array_equal(downsample_frames(ids, keep_every=2), [0, 2, 4, 6, 8])
    np.testing.assert_array_equal(downsample_frames(ids, keep_every=4), [0, 4, 8])
    np.testing.assert_array_equal(downsample_frames(ids, 2, drop=[4, 5]), [0, 2, 6, 8])
    np.testing.assert_array_equal(
        downsample_frames(range(3, 9), 2), [4, 6, 8]
    )  # ids, not positions
    np.testing.assert_array_equal(downsample_frames(ids, drop=np.array([0, 9])), np.arange(1, 9))
    with pytest.raises(InputError):
        downsample_frames(ids, keep_every=0)
    assert [keep_every_for_hz(h) for h in (10, 5, 2.5, 2, 1)] == [1, 2, 4, 5, 10]
    with pytest.raises(InputError, match="integer"):
        keep_every_for_hz(3)
    with pytest.raises(InputError):
        keep_every_for_hz(20)


def test_seqmap_round_trip(tmp_path):
    path = tmp_path / "evaluate_tracking.seqmap.val"
    write_seqmap(path, {"0001": 447, "0006": 270})
    assert path.read_text() == "0001 empty 000000 000447\n0006 empty 000000 000270\n"
    assert read_seqmap(path) == [SeqmapEntry("0001", 0, 447), SeqmapEntry("0006", 0, 270)]
    write_seqmap(path, [("0002", 5, 100), SeqmapEntry("0003", 0, 10)])
    assert read_seqmap(path)[0] == ("0002", 5, 100)
    path.write_text("0001 empty 000000\n")
    with pytest.raises(KittiFormatError, match=r"seqmap.val:1: expected 4 columns"):
        read_seqmap(path)
    path.write_text("0001 empty 000000 x\n")
    with pytest.raises(KittiFormatError, match="frame count is not a number"):
        read_seqmap(path)


def test_sequence_reader(tmp_path):
    root = make_root(tmp_path)
    seq = KittiSequence(root, 3, detections="pointrcnn_Car_val")
    assert len(seq) == 6 and seq.sequence == "0003"
    frames = list(seq)
    assert [f.index for f in frames] == list(range(6))
    for f in frames:
        assert f.points.shape == (10 + f.index, 4) and (f.points == f.index).all()
        assert len(f.labels) == 2 and (f.labels.frame == f.index).all()
        assert f.calib is seq.calib
    # detections skip frames 1, 4, 5: those frames have empty detections
    assert [len(f.detections) for f in frames] == [3, 0, 3, 3, 0, 0]
    # ego poses: world-from-LiDAR, moving 1.5 m a frame along x
    moved = frames[2].pose_world_lidar[:3, 3] - frames[0].pose_world_lidar[:3, 3]
    np.testing.assert_allclose(moved, [3.0, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(frames[4].pose_world_lidar, seq.poses_world_lidar[4])
    np.testing.assert_allclose(seq.poses_world_lidar, oxts_to_lidar_poses(seq.oxts, seq.calib))
    # down-sampled: positions index the kept frames
    half = KittiSequence(root, "0003", frame_ids=downsample_frames(range(6), 2))
    assert len(half) == 3 and [f.index for f in half] == [0, 2, 4] and half[-1].index == 4
    assert half[1].detections is None
    with pytest.raises(IndexError):
        half[3]


def test_sequence_without_labels_oxts_or_points(tmp_path):
    root = make_root(tmp_path, oxts=False)
    (root / "training" / "label_02" / "0003.txt").unlink()
    seq = KittiSequence(root, "0003")
    assert len(seq) == 6 and seq[0].labels is None and seq[0].pose_world_lidar is None
    labels_only = KittiSequence(make_root(tmp_path / "b"), "0003", load_points=False)
    assert labels_only[5].points is None and len(labels_only[5].labels) == 2


def test_sequence_errors(tmp_path):
    root = make_root(tmp_path, skip_bins=(2,))
    seq = KittiSequence(root, "0003")
    assert seq[1].index == 1
    with pytest.raises(KittiFormatError, match=r"000002.bin: missing velodyne file for frame 2"):
        seq[2]
    with pytest.raises(KittiFormatError, match="detection file not found"):
        KittiSequence(root, "0003", detections="pointrcnn_Car_test")
    with pytest.raises(KittiFormatError, match="calib file not found"):
        KittiSequence(root, "0004")
    with pytest.raises(KittiFormatError, match="outside the sequence"):
        KittiSequence(root, "0003", frame_ids=[0, 6])
    oxts = root / "training" / "oxts" / "0003.txt"
    oxts.write_text("".join(oxts.read_text().splitlines(keepends=True)[:4]))
    with pytest.raises(KittiFormatError, match="oxts has 4 lines but the sequence has 6 frames"):
        KittiSequence(root, "0003")
    label = root / "training" / "label_02" / "0003.txt"
    label.write_text(label.read_text() + "7 1 Car 0 0 1 2 3\n")
    with pytest.raises(KittiFormatError, match=r"0003.txt:13: expected 17 or 18 columns"):
        KittiSequence(root, "0003")


def test_layout_paths(tmp_path):
    from flowmot.kitti import layout

    assert layout.velodyne_path(tmp_path, 3, 12) == tmp_path / "training/velodyne/0003/000012.bin"
    assert layout.calib_path(tmp_path, "0003") == tmp_path / "training/calib/0003.txt"
    assert layout.label_path(tmp_path, 3, "testing") == tmp_path / "testing/label_02/0003.txt"
    assert layout.oxts_path(tmp_path, 3) == tmp_path / "training/oxts/0003.txt"
    assert (
        layout.detection_path(tmp_path, "pointrcnn_Car_val", 1)
        == tmp_path / "detection/pointrcnn_Car_val/0001.txt"
    )
    assert layout.split_path(tmp_path, "val") == tmp_path / "splits/val.txt"
    assert layout.scene_flow_path(tmp_path, 2, 7) == tmp_path / "scene_flow/0002/000007.npz"
    assert layout.results_path(tmp_path / "R", "0019") == tmp_path / "R/data/0019.txt"
    # the reader and the path helpers agree
    root = make_root(tmp_path / "root")
    assert KittiSequence(root, 3).velodyne_path(4) == layout.velodyne_path(root, 3, 4)
