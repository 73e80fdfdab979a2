"""Oxts records: file round trip, Mercator poses and their inverse."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from flowmot.errors import KittiFormatError
from flowmot.kitti import (
    OXTS_FIELDS,
    default_calib,
    format_oxts,
    lidar_poses_to_imu_poses,
    oxts_to_lidar_poses,
    oxts_to_poses,
    poses_to_oxts,
    read_oxts,
    relative_pose,
    write_oxts,
)

# Two oxts lines in KITTI's format, with values like those of a 2011_09_26 drive.
OXTS_TEXT = """\
49.011212804408 8.4228850417969 112.83492279053 0.022447 1e-05 -1.2219096732051 -3.3256321640686 1.1384311814592 3.5147680214713 0.037625160413037 -0.03878884255623 -0.29437452763793 0.037166856911681 9.9957603838191 -0.30581030723572 -0.19635662777867 9.9942926756995 -0.017332573892644 0.024792399672496 0.14511004519127 -0.017498439162235 0.026620227855207 0.14510239362209 0.49117650700793 0.068473049965337 4 10 4 4 0
49.011214936044 8.4228853405298 112.83492279053 0.022457 1.4e-05 -1.2206486732051 -3.3176442382431 1.1384311814592 3.5071840215779 0.023745080414377 -0.03878884255623 -0.23137452763793 0.028466856911681 9.9357603838191 -0.24021030723572 -0.18825662777867 9.9312926756995 -0.022032573892644 0.023892399672496 0.14881004519127 -0.022098439162235 0.027420227855207 0.14870239362209 0.49117650700793 0.068473049965337 4 10 4 4 0
"""  # noqa: E501


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    rpy = np.stack(
        [rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-np.pi, np.pi, n)], 1
    )
    poses[:, :3, :3] = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    poses[:, :3, 3] = np.cumsum(rng.normal(size=(n, 3)) * [3.0, 3.0, 0.1], axis=0)
    poses[0, :3, 3] = 0.0
    return poses


def test_real_lines_and_file_round_trip(tmp_path):
    path = tmp_path / "0000.txt"
    path.write_text(OXTS_TEXT)
    oxts = read_oxts(path)
    assert oxts.shape == (2, 30) and len(OXTS_FIELDS) == 30
    assert oxts[0, 0] == 49.011212804408 and oxts[1, 5] == -1.2206486732051
    np.testing.assert_array_equal(oxts[0, 25:], [4, 10, 4, 4, 0])
    write_oxts(tmp_path / "copy.txt", oxts)
    np.testing.assert_array_equal(read_oxts(tmp_path / "copy.txt"), oxts)
    assert format_oxts(read_oxts(tmp_path / "copy.txt")) == (tmp_path / "copy.txt").read_text()


def test_poses_follow_the_devkit_formula():
    oxts = read_oxts_text(OXTS_TEXT)
    poses = oxts_to_poses(oxts)
    np.testing.assert_array_equal(poses[0, :3, 3], 0.0)
    # independent reference: the KITTI devkit formula written out with scipy rotations
    er = 6378137.0
    scale = np.cos(oxts[0, 0] * np.pi / 180)
    t = np.stack(
        [
            scale * oxts[:, 1] * np.pi * er / 180,
            scale * er * np.log(np.tan((90 + oxts[:, 0]) * np.pi / 360)),
            oxts[:, 2],
        ],
        axis=1,
    )
    np.testing.assert_allclose(poses[:, :3, 3], t - t[0], atol=1e-6)
    r = Rotation.from_euler("xyz", oxts[:, 3:6]).as_matrix()  # extrinsic x,y,z = Rz Ry Rx
    np.testing.assert_allclose(poses[:, :3, :3], r, atol=1e-12)
    # frame 0 -> 1 moves about 0.35 m (3.5 m/s at 10 Hz)
    assert 0.2 < np.linalg.norm(poses[1, :3, 3]) < 0.5


def read_oxts_text(text: str) -> np.ndarray:
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "o.txt"
        path.write_text(text)
        return read_oxts(path)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 30),
    lat=st.floats(-70, 70),
    lon=st.floats(-179, 179),
    alt=st.floats(-100, 3000),
)
def test_pose_round_trip(seed, n, lat, lon, alt):
    poses = random_poses(np.random.default_rng(seed), n)
    oxts = poses_to_oxts(poses, (lat, lon, alt), hz=10)
    assert oxts[0, 0] == pytest.approx(lat, abs=1e-9) and oxts[0, 1] == pytest.approx(lon, abs=1e-9)
    back = oxts_to_poses(oxts)
    np.testing.assert_allclose(back[:, :3, :3], poses[:, :3, :3], atol=1e-9)
    np.testing.assert_allclose(back[:, :3, 3], poses[:, :3, 3], atol=1e-7)


def test_round_trip_through_the_file_and_velocities(tmp_path):
    poses = random_poses(np.random.default_rng(1), 12)
    write_oxts(tmp_path / "o.txt", poses_to_oxts(poses, (49.0, 8.4, 110.0), hz=10))
    oxts = read_oxts(tmp_path / "o.txt")
    np.testing.assert_allclose(oxts_to_poses(oxts)[:, :3, 3], poses[:, :3, 3], atol=1e-7)
    step = (poses[1, :3, 3] - poses[0, :3, 3]) * 10
    np.testing.assert_allclose(oxts[0, [7, 6, 10]], step, atol=1e-9)  # ve, vn, vu
    forward = poses[0, :3, :3].T @ step
    np.testing.assert_allclose(oxts[0, [8, 9]], forward[:2], atol=1e-9)  # vf, vl


def test_lidar_poses_and_relative_pose():
    calib = default_calib()
    poses_lidar = random_poses(np.random.default_rng(2), 6)
    imu = lidar_poses_to_imu_poses(poses_lidar, calib)
    imu = imu.copy()
    offset = imu[0, :3, 3].copy()
    imu[:, :3, 3] -= offset  # the oxts world origin is frame 0's IMU
    back = oxts_to_lidar_poses(poses_to_oxts(imu, (48.0, 11.0, 500.0)), calib)
    expected = poses_lidar.copy()
    expected[:, :3, 3] -= offset
    np.testing.assert_allclose(back, expected, atol=1e-7)
    # a static world point seen from frames 0 and 3
    point_world = np.array([5.0, -2.0, 1.0, 1.0])
    in0, in3 = (
        np.linalg.inv(poses_lidar[0]) @ point_world,
        np.linalg.inv(poses_lidar[3]) @ point_world,
    )
    np.testing.assert_allclose(relative_pose(poses_lidar, 0, 3) @ in0, in3, atol=1e-9)


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda t: t.replace(" 4 10 4 4 0", " 4 10 4 4"), "expected 30 columns, found 29"),
        (lambda t: t.replace("112.83492279053", "nan", 1), "alt is not finite"),
        (lambda t: t.replace(" 4 10 4 4 0", " 4 10 4 4 0.5", 1), "orimode must be an integer"),
        (lambda t: t.replace("0.022447", "abc", 1), "roll is not a number"),
    ],
)
def test_malformed_oxts(tmp_path, change, reason):
    path = tmp_path / "bad.txt"
    path.write_text(change(OXTS_TEXT))
    with pytest.raises(KittiFormatError, match=reason) as info:
        read_oxts(path)
    assert str(info.value).startswith(f"{path}:1: ")


def test_bad_pose_input():
    with pytest.raises(Exception, match="4, 4"):
        poses_to_oxts(np.eye(3)[None], (0, 0, 0))
    with pytest.raises(Exception, match="Mercator"):
        poses_to_oxts(np.eye(4)[None], (89.0, 0, 0))
