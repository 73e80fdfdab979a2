"""label_02 / results files, AB3DMOT detections and velodyne .bin files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.errors import KittiFormatError
from flowmot.kitti import (
    Detections,
    TrackingRows,
    default_calib,
    format_detections,
    format_tracking,
    read_detections,
    read_tracking,
    read_velodyne,
    write_detections,
    write_tracking,
    write_velodyne,
)
from tests.kitti.conftest import random_boxes_lidar

# label_02 lines as in KITTI sequence 0000, frame 0: a DontCare, a Van, a Cyclist.
LABEL_TEXT = """\
0 -1 DontCare -1 -1 -10.000000 219.310000 188.490000 245.500000 218.560000 -1.000000 -1.000000 -1.000000 -1000.000000 -1000.000000 -1000.000000 -10.000000
0 0 Van 0 0 -1.793451 296.744956 161.752147 455.226042 292.372804 2.000000 1.823255 4.433886 -4.552284 1.858523 13.410495 -2.115488
0 1 Cyclist 0 0 -1.936993 737.619499 161.531951 931.112229 374.000000 1.739063 0.824591 1.785241 1.640400 1.675660 5.776261 -1.675458
"""  # noqa: E501


def random_rows(rng: np.random.Generator, n: int, with_score: bool) -> TrackingRows:
    calib = default_calib()
    boxes = random_boxes_lidar(rng, n)
    types = list(rng.choice(["Car", "Van", "Pedestrian", "Cyclist", "DontCare"], n))
    rows = TrackingRows.from_lidar_boxes(
        rng.integers(0, 500, n),
        rng.integers(-1, 10000, n),
        types,
        boxes,
        calib,
        score=rng.normal(size=n) * 5 if with_score else None,
        truncated=rng.integers(0, 3, n),
        occluded=rng.integers(0, 4, n),
    )
    return rows


def assert_rows_close(a: TrackingRows, b: TrackingRows, atol: float) -> None:
    assert len(a) == len(b) and a.type == b.type
    for name in ("frame", "track_id", "truncated", "occluded"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for name in ("alpha", "bbox", "dims_hwl", "location", "rotation_y"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=0)
    assert (a.score is None) == (b.score is None)
    if a.score is not None:
        np.testing.assert_allclose(a.score, b.score, atol=atol, rtol=0)


def test_real_label_lines_parse(tmp_path):
    path = tmp_path / "0000.txt"
    path.write_text(LABEL_TEXT)
    rows = read_tracking(path)
    assert rows.type == ["DontCare", "Van", "Cyclist"] and rows.score is None
    np.testing.assert_array_equal(rows.track_id, [-1, 0, 1])
    np.testing.assert_array_equal(rows.truncated, [-1, 0, 0])
    np.testing.assert_allclose(rows.location[1], [-4.552284, 1.858523, 13.410495])
    np.testing.assert_allclose(rows.dims_hwl[2], [1.739063, 0.824591, 1.785241])
    assert rows.without_dontcare().type == ["Van", "Cyclist"]
    np.testing.assert_array_equal(rows.dontcare_mask(), [True, False, False])
    # written back byte-identical
    write_tracking(tmp_path / "copy.txt", rows)
    assert (tmp_path / "copy.txt").read_text() == LABEL_TEXT
    # the Van in LiDAR frame: in front (x > 0), on the left of the sensor's x axis
    # is camera -x: the Van at x_cam -4.55 is on the left (y_lidar > 0)
    van = rows.at_frame(0).of_types("Van").boxes_lidar(default_calib())
    assert van[0, 0] > 13 and van[0, 1] > 4 and van[0, 3] == pytest.approx(4.433886)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 30), with_score=st.booleans())
def test_tracking_round_trip(tmp_path_factory, seed, n, with_score):
    rows = random_rows(np.random.default_rng(seed), n, with_score)
    path = tmp_path_factory.mktemp("trk") / "0001.txt"
    write_tracking(path, rows)
    back = read_tracking(path)
    if n == 0:
        assert len(back) == 0
        return
    assert_rows_close(back, rows, atol=5e-7)
    assert format_tracking(back) == path.read_text()  # exact to the written precision


def test_tracking_select_concat_and_lidar_boxes():
    rng = np.random.default_rng(0)
    calib = default_calib()
    boxes = random_boxes_lidar(rng, 10)
    rows = TrackingRows.from_lidar_boxes(
        np.arange(10) % 3, np.arange(10), ["Car"] * 10, boxes, calib, score=np.linspace(0, 1, 10)
    )
    np.testing.assert_allclose(rows.boxes_lidar(calib), boxes, atol=1e-9)
    parts = [rows.at_frame(f) for f in range(3)]
    assert [len(p) for p in parts] == [4, 3, 3]
    joined = TrackingRows.concat(parts)
    assert sorted(joined.track_id.tolist()) == list(range(10))
    assert len(rows.select(np.array([2, 5]))) == 2
    assert TrackingRows.concat([rows, TrackingRows.empty()]).score is None


@pytest.mark.parametrize(
    "line, reason",
    [
        ("0 1 Car 0 0 1 2 3 4 5 6 7 8 9 10 11", "expected 17 or 18 columns, found 16"),
        ("0 1 Car 0 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14", "expected 17 or 18 columns, found 19"),
        ("0 1 Car 0 0 1 2 3 four 5 6 7 8 9 10 11 12", "x2 is not a number: 'four'"),
        ("0 1 Car 0 0 1 2 3 4 5 6 7 8 9 10 nan 12", "z is not finite"),
        ("0 1 Car 0 0 1 2 3 4 5 6 7 8 9 10 11 inf", "rotation_y is not finite"),
        ("x 1 Car 0 0 1 2 3 4 5 6 7 8 9 10 11 12", "frame is not a number"),
        ("0 1.5 Car 0 0 1 2 3 4 5 6 7 8 9 10 11 12", "track_id must be an integer"),
    ],
)
def test_malformed_tracking_lines(tmp_path, line, reason):
    path = tmp_path / "bad.txt"
    path.write_text(LABEL_TEXT + line + "\n")
    with pytest.raises(KittiFormatError, match=reason) as info:
        read_tracking(path)
    assert str(info.value).startswith(f"{path}:4: ")


def test_mixed_column_counts_and_missing_file(tmp_path):
    path = tmp_path / "mixed.txt"
    path.write_text(LABEL_TEXT + "1 3 Car 0 0 1 2 3 4 5 6 7 8 9 10 11 12 0.9\n")
    with pytest.raises(KittiFormatError, match=f"{path}:4: found 18 columns but earlier"):
        read_tracking(path)
    with pytest.raises(KittiFormatError, match="tracking file not found"):
        read_tracking(tmp_path / "missing.txt")


def test_empty_tracking_file_and_blank_lines(tmp_path):
    (tmp_path / "empty.txt").write_text("")
    assert len(read_tracking(tmp_path / "empty.txt")) == 0
    (tmp_path / "blank.txt").write_text("\n" + LABEL_TEXT + "\n\n")
    assert len(read_tracking(tmp_path / "blank.txt")) == 3


def test_writer_refuses_bad_rows(tmp_path):
    rows = random_rows(np.random.default_rng(0), 3, True)
    rows.type[0] = "Person sitting"
    with pytest.raises(Exception, match="without spaces"):
        write_tracking(tmp_path / "x.txt", rows)
    rows.type[0] = "Car"
    rows.location[1, 0] = np.nan
    with pytest.raises(Exception, match="NaN"):
        write_tracking(tmp_path / "x.txt", rows)
    assert not (tmp_path / "x.txt").exists()


# ---- AB3DMOT detections -----------------------------------------------------

DET_TEXT = """\
0,2,298.3125,165.1800,458.2292,293.4391,8.2981,1.9605,1.8137,4.3329,-4.5461,1.8084,13.3645,-2.1045,-1.7821
0,2,755.4626,159.8453,958.6240,374.0000,7.4506,1.6868,1.6477,4.0179,2.4427,1.6512,8.3587,-1.5587,-1.8417
2,1,1.0,2.0,3.0,4.0,-0.5,1.7,0.6,0.8,1.0,1.6,9.0,0.1,0.0
"""  # noqa: E501


def test_real_detection_lines(tmp_path):
    path = tmp_path / "0000.txt"
    path.write_text(DET_TEXT)
    dets = read_detections(path)
    assert len(dets) == 3 and dets.type == ["Car", "Car", "Pedestrian"]
    np.testing.assert_array_equal(dets.frame, [0, 0, 2])
    assert dets.score[0] == 8.2981 and dets.alpha[1] == -1.8417
    np.testing.assert_allclose(dets.location[0], [-4.5461, 1.8084, 13.3645])
    assert len(dets.at_frame(1)) == 0  # a skipped frame: no detections
    assert len(dets.of_type("Car")) == 2
    boxes = dets.boxes_lidar(default_calib())
    np.testing.assert_allclose(boxes[0, 3:6], [4.3329, 1.8137, 1.9605])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 40))
def test_detection_round_trip(tmp_path_factory, seed, n):
    rng = np.random.default_rng(seed)
    calib = default_calib()
    boxes = random_boxes_lidar(rng, n)
    dets = Detections.from_lidar_boxes(
        rng.integers(0, 100, n),
        list(rng.choice(["Car", "Pedestrian", "Cyclist"], n)),
        boxes,
        rng.normal(size=n),
        calib,
    )
    path = tmp_path_factory.mktemp("det") / "0001.txt"
    write_detections(path, dets)
    back = read_detections(path)
    assert len(back) == n
    if n:
        np.testing.assert_array_equal(back.frame, dets.frame)
        np.testing.assert_array_equal(back.type_id, dets.type_id)
        for name in ("bbox", "score", "dims_hwl", "location", "rotation_y", "alpha"):
            np.testing.assert_allclose(getattr(back, name), getattr(dets, name), atol=5e-7)
        np.testing.assert_allclose(back.boxes_lidar(calib)[:, :6], boxes[:, :6], atol=2e-6)
    assert format_detections(back) == path.read_text()


def test_empty_detection_file_is_valid(tmp_path):
    (tmp_path / "0000.txt").write_text("")
    dets = read_detections(tmp_path / "0000.txt")
    assert len(dets) == 0 and dets.boxes_lidar(default_calib()).shape == (0, 7)


@pytest.mark.parametrize(
    "line, reason",
    [
        ("0,2,1,2,3,4,5,6,7,8,9,10,11,12", "expected 15 columns, found 14"),
        ("0 2 1 2 3 4 5 6 7 8 9 10 11 12 13", "expected 15 columns, found 1"),
        ("0,4,1,2,3,4,5,6,7,8,9,10,11,12,13", "type_id must be 1"),
        ("0,2,1,2,3,4,NaN,6,7,8,9,10,11,12,13", "score is not finite"),
        ("0,2,1,2,3,4,5,6,7,8,9,10,11,twelve,13", "rotation_y is not a number"),
        ("0.5,2,1,2,3,4,5,6,7,8,9,10,11,12,13", "frame must be an integer"),
    ],
)
def test_malformed_detection_lines(tmp_path, line, reason):
    path = tmp_path / "bad.txt"
    path.write_text(DET_TEXT + line + "\n")
    with pytest.raises(KittiFormatError, match=reason) as info:
        read_detections(path)
    assert str(info.value).startswith(f"{path}:4: ")


# ---- velodyne ---------------------------------------------------------------


@settings(max_examples=20, deadline=None)
@given(n=st.integers(0, 2000), seed=st.integers(0, 1000))
def test_velodyne_round_trip(tmp_path_factory, n, seed):
    points = np.random.default_rng(seed).normal(size=(n, 4)).astype(np.float32) * 30
    path = tmp_path_factory.mktemp("velo") / "000000.bin"
    write_velodyne(path, points)
    assert path.stat().st_size == 16 * n
    back = read_velodyne(path)
    assert back.dtype == np.float32 and back.shape == (n, 4)
    np.testing.assert_array_equal(back, points)
    # little-endian, headerless, as np.fromfile reads KITTI files
    np.testing.assert_array_equal(np.fromfile(path, "<f4").reshape(-1, 4), points)


def test_velodyne_three_columns_get_zero_reflectance(tmp_path):
    write_velodyne(tmp_path / "a.bin", np.ones((5, 3)))
    np.testing.assert_array_equal(read_velodyne(tmp_path / "a.bin")[:, 3], 0.0)


def test_bad_velodyne_files(tmp_path):
    path = tmp_path / "000003.bin"
    path.write_bytes(np.ones(9, np.float32).tobytes())
    with pytest.raises(KittiFormatError, match=rf"{path}: size 36 bytes is not a multiple of 16"):
        read_velodyne(path)
    with pytest.raises(KittiFormatError, match="velodyne file not found"):
        read_velodyne(tmp_path / "missing.bin")
    path.write_bytes(np.array([1, 2, np.nan, 0], np.float32).tobytes())
    with pytest.raises(KittiFormatError, match="point 0 has a non-finite value"):
        read_velodyne(path)
    with pytest.raises(Exception, match="shape"):
        write_velodyne(tmp_path / "x.bin", np.ones((4, 5)))
