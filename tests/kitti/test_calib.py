"""Calib files: both spellings, round trips, bad input, point transforms."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.errors import KittiFormatError
from flowmot.kitti import Calib, default_calib, format_calib, read_calib, write_calib
from tests.kitti.conftest import random_calib

# A real KITTI tracking calib file (0000.txt of the 2011_09_26 rig), tracking spelling.
TRACKING_TEXT = """\
P0: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 0.000000000000e+00 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.875744000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.745884000000e-03
P3: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.395242000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.199936000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.729905000000e-03
R_rect 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_cam 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_velo 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
"""  # noqa: E501


def object_spelling(text: str) -> str:
    """The same file in the object-benchmark spelling (AB3DMOT's converted files)."""
    return (
        text.replace("R_rect ", "R0_rect: ")
        .replace("Tr_velo_cam ", "Tr_velo_to_cam: ")
        .replace("Tr_imu_velo ", "Tr_imu_to_velo: ")
    )


def test_both_spellings_parse_to_the_same_matrices(tmp_path):
    (tmp_path / "tracking.txt").write_text(TRACKING_TEXT)
    (tmp_path / "object.txt").write_text(object_spelling(TRACKING_TEXT))
    a = read_calib(tmp_path / "tracking.txt")
    b = read_calib(tmp_path / "object.txt")
    for name in ("P0", "P1", "P2", "P3", "R_rect", "Tr_velo_cam", "Tr_imu_velo"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.P2[0, 3] == 44.85728
    assert a.R_rect[0, 1] == 9.837760e-03
    assert a.Tr_velo_cam[2, 3] == -2.717806e-01
    assert a.Tr_imu_velo[0, 3] == -8.086759e-01
    assert a.image_size == (1242, 375)


def test_write_read_round_trip_is_exact_for_read_values(tmp_path):
    (tmp_path / "in.txt").write_text(TRACKING_TEXT)
    calib = read_calib(tmp_path / "in.txt")
    write_calib(tmp_path / "out.txt", calib)
    assert (tmp_path / "out.txt").read_text() == TRACKING_TEXT
    again = read_calib(tmp_path / "out.txt")
    assert again.allclose(calib, atol=0.0)


def test_random_calib_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    for k in range(10):
        calib = random_calib(rng)
        write_calib(tmp_path / f"{k}.txt", calib)
        assert read_calib(tmp_path / f"{k}.txt").allclose(calib, atol=1e-9)


def test_missing_optional_entries():
    text = (
        "P2: "
        + " ".join(["1"] * 12)
        + "\nTr_velo_cam "
        + " ".join(str(v) for v in default_calib().Tr_velo_cam.ravel())
    )
    from flowmot.kitti.calib import parse_calib_lines

    calib = parse_calib_lines(text.splitlines())
    np.testing.assert_array_equal(calib.R_rect, np.eye(3))
    assert calib.Tr_imu_velo is None and calib.P0 is None
    assert "Tr_imu_velo" not in format_calib(calib)


def test_default_calib_rig():
    calib = default_calib()
    assert calib.P2[0, 0] == calib.P2[1, 1] == 721.5377
    assert (calib.P2[0, 2], calib.P2[1, 2]) == (609.5593, 172.854)
    assert calib.P2[0, 3] == 44.857
    assert calib.image_size == (1242, 375)
    # LiDAR origin: 0.27 m behind and 0.08 m above cam0 -> cam coordinates (0, -0.08, -0.27)
    np.testing.assert_allclose(calib.lidar_to_cam(np.zeros((1, 3))), [[0.0, -0.08, -0.27]])
    # forward / left / up in LiDAR = +z / -x / -y in camera
    axes_cam = calib.lidar_to_cam(np.eye(3)) - calib.lidar_to_cam(np.zeros((3, 3)))
    np.testing.assert_allclose(axes_cam, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(calib.Tr_imu_velo[:, 3], [-0.81, 0.32, -0.80])
    np.testing.assert_allclose(calib.Tr_imu_velo[:, :3], np.eye(3))


def test_point_transforms_invert_and_project():
    rng = np.random.default_rng(0)
    calib = random_calib(rng)
    points_lidar = rng.uniform(-50, 50, size=(200, 3))
    np.testing.assert_allclose(
        calib.cam_to_lidar(calib.lidar_to_cam(points_lidar)), points_lidar, atol=1e-9
    )
    points_lidar[:, 0] = np.abs(points_lidar[:, 0]) + 5
    uv = calib.project_to_image(points_lidar)
    # independent reference: the KITTI formula written out
    r4, t4 = np.eye(4), np.eye(4)
    r4[:3, :3], t4[:3] = calib.R_rect, calib.Tr_velo_cam
    x = calib.P2 @ r4 @ t4 @ np.concatenate([points_lidar, np.ones((200, 1))], axis=1).T
    np.testing.assert_allclose(uv, (x[:2] / x[2]).T, rtol=1e-12)
    behind = calib.project_to_image(np.array([[-10.0, 0.0, 0.0]]))
    assert np.isnan(behind).all()


@pytest.mark.parametrize(
    "text, reason",
    [
        ("Tr_velo_cam " + " ".join(["0"] * 12), "no P2"),
        ("P2: " + " ".join(["1"] * 12), "no Tr_velo_cam / Tr_velo_to_cam"),
        ("P2: 1 2 3\nTr_velo_cam " + " ".join(["0"] * 12), "P2 needs 12 values, found 3"),
        ("P2: " + " ".join(["1"] * 11) + " x\n", "P2 value 12 is not a number"),
        ("P2: " + " ".join(["1"] * 11) + " nan\n", "P2 value 12 is not finite"),
        ("P2: " + " ".join(["1"] * 12) + "\nP2: " + " ".join(["1"] * 12), "given twice"),
    ],
)
def test_bad_calib_names_file_and_line(tmp_path, text, reason):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(KittiFormatError, match=reason) as info:
        read_calib(path)
    assert str(path) in str(info.value)
    if "values" in reason or "number" in reason or "finite" in reason:
        assert f"{path}:1:" in str(info.value)
    if "twice" in reason:
        assert f"{path}:2:" in str(info.value)


def test_singular_and_missing_calib(tmp_path):
    path = tmp_path / "singular.txt"
    path.write_text("P2: " + " ".join(["1"] * 12) + "\nTr_velo_cam " + " ".join(["0"] * 12))
    with pytest.raises(KittiFormatError, match="singular"):
        read_calib(path)
    with pytest.raises(KittiFormatError, match="calib file not found"):
        read_calib(tmp_path / "none.txt")


def test_calib_constructor_validates_shapes():
    base = default_calib()
    with pytest.raises(Exception, match="P2"):
        Calib(P2=np.eye(3), R_rect=base.R_rect, Tr_velo_cam=base.Tr_velo_cam)
