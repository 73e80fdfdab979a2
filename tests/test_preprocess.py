"""Expanded field of view, sensor height and ground labelling (RANSAC, Patchwork++)."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.errors import InputError
from flowmot.preprocess import (
    DEFAULT_SENSOR_HEIGHT,
    GROUND_METHODS,
    camera_half_fov_deg,
    estimate_sensor_height,
    expanded_fov_mask,
    fit_ground_plane_ransac,
    flow_input_points,
    ground_mask,
    ground_mask_patchwork,
    ground_mask_ransac,
)


def test_fov_mask_by_azimuth():
    points = np.array([[10, 0, 0], [10, 8.0, 0], [10, 10.0, 0], [-10, 0, 0], [10, -9.0, 0]])
    # azimuths: 0, 38.7, 45, 180, -42 degrees
    assert expanded_fov_mask(points, 41.2, 0.0).tolist() == [True, True, False, False, False]
    assert expanded_fov_mask(points, 41.2, 5.0).tolist() == [True, True, True, False, True]
    assert expanded_fov_mask(np.zeros((0, 3))).shape == (0,)


def test_camera_half_fov_from_intrinsics():
    p2 = np.array([[721.5377, 0, 609.5593, 44.857], [0, 721.5377, 172.854, 0], [0, 0, 1, 0]])
    calib = SimpleNamespace(P2=p2, image_size=(1242, 375))
    assert camera_half_fov_deg(calib) == pytest.approx(np.degrees(np.arctan(632.4407 / 721.5377)))


def make_scene(rng, tilt=0.0):
    def ground_height(x):
        return -1.73 + np.tan(tilt) * x

    ground = np.column_stack([rng.uniform(-40, 40, 20000), rng.uniform(-40, 40, 20000)])
    ground_z = ground_height(ground[:, 0]) + rng.normal(0, 0.02, len(ground))
    car = rng.uniform([5, -1, 0.3], [9, 1, 1.8], (3000, 3))
    wall = np.column_stack([rng.uniform(-40, 40, 3000), np.full(3000, 12.0)])
    wall = np.column_stack([wall, rng.uniform(0.3, 2.5, 3000)])
    objects = np.vstack([car, wall])
    objects[:, 2] += ground_height(objects[:, 0])
    points = np.vstack([np.column_stack([ground, ground_z]), objects])
    truth = np.zeros(len(points), bool)
    truth[: len(ground)] = True
    return points, truth


@pytest.mark.parametrize("tilt", [0.0, np.radians(3)])
def test_ransac_recovers_ground(tilt):
    rng = np.random.default_rng(3)
    points, truth = make_scene(rng, tilt)
    plane = fit_ground_plane_ransac(points, seed=0)
    expected_normal = np.array([-np.sin(tilt), 0, np.cos(tilt)])
    assert np.degrees(np.arccos(plane[:3] @ expected_normal)) < 0.5
    mask = ground_mask_ransac(points, seed=0)
    assert mask[truth].mean() > 0.99
    # Object points well above the ground are never labelled ground.
    assert not mask[~truth].any()


def test_ground_mask_degenerate_inputs():
    assert ground_mask_ransac(np.zeros((0, 3))).shape == (0,)
    assert not ground_mask_ransac(np.array([[0, 0, 0], [1, 1, 1.0]])).any()
    # A vertical wall only: no level plane, nothing labelled ground.
    rng = np.random.default_rng(0)
    wall = np.column_stack([np.full(500, 5.0), rng.uniform(-5, 5, 500), rng.uniform(0, 3, 500)])
    assert not ground_mask_ransac(wall).any()


def test_same_seed_same_labels():
    points, _ = make_scene(np.random.default_rng(9))
    assert (ground_mask_ransac(points, seed=4) == ground_mask_ransac(points, seed=4)).all()


def test_flow_input_points_are_non_ground_in_the_expanded_view():
    points, truth = make_scene(np.random.default_rng(2))
    kept = flow_input_points(points, 41.2, 10.0, ground="ransac")
    azimuth = np.degrees(np.arctan2(kept[:, 1], kept[:, 0]))
    assert np.all(np.abs(azimuth) <= 51.2)
    assert len(kept) > 0
    # Only object points survive: every kept point is at least 0.15 m above the ground.
    assert np.all(kept[:, 2] > -1.73 + 0.15)
    # Patchwork++ (the default) keeps a few noisy ground points (> 2.5 sigma off its planes).
    kept = flow_input_points(points, 41.2, 10.0)
    assert np.mean(kept[:, 2] > -1.73 + 0.15) > 0.97


@pytest.mark.parametrize("method", GROUND_METHODS)
def test_ground_mask_methods_recover_the_ground(method):
    points, truth = make_scene(np.random.default_rng(5))
    mask = ground_mask(points, method=method)
    assert mask[truth].mean() > 0.95
    assert mask[~truth].mean() < 0.05


def test_patchwork_is_deterministic_and_handles_bad_rows():
    points, _ = make_scene(np.random.default_rng(6))
    bad = points.copy()
    bad[:3] = np.nan
    first = ground_mask(bad)
    assert (first == ground_mask(bad)).all()  # no state kept between scans
    assert not first[:3].any()
    assert ground_mask(np.zeros((0, 3))).shape == (0,)
    assert not ground_mask(np.array([[0, 0, 0], [1, 1, 1.0]])).any()
    with pytest.raises(InputError, match="unknown ground method"):
        ground_mask(points, method="magic")


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), limit=st.floats(5.0, 179.0),
       dtype=st.sampled_from([np.float32, np.float64]))
def test_fov_mask_is_the_azimuth_test(seed, limit, dtype):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-60, 60, (2000, 3)).astype(dtype)
    azimuth = np.degrees(np.arctan2(points[:, 1].astype(np.float64), points[:, 0]))
    clear = np.abs(np.abs(azimuth) - limit) > 1e-6  # off the boundary, where rounding decides
    mask = expanded_fov_mask(points, limit, 0.0)
    np.testing.assert_array_equal(mask[clear], (np.abs(azimuth) <= limit)[clear])


def test_fov_mask_drops_non_finite_rows():
    points = np.array([[10, 0, 0], [np.nan, 0, 0], [10, np.nan, 0], [10, 0, np.inf]])
    assert expanded_fov_mask(points, 41.2, 10.0).tolist() == [True, False, False, False]


def test_sensor_height_of_a_flat_scene():
    points, _ = make_scene(np.random.default_rng(4))  # ground at z = -1.73, 0.02 m noise
    assert estimate_sensor_height(points) == pytest.approx(1.73, abs=0.02)
    wall = np.column_stack([np.full(500, 5.0), np.linspace(-5, 5, 500), np.linspace(0, 3, 500)])
    assert estimate_sensor_height(wall) == DEFAULT_SENSOR_HEIGHT  # no level plane


REAL_SCANS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / \
    "kitti-raw-2011_09_26-sample" / "velodyne_points" / "data"


@pytest.mark.skipif(not REAL_SCANS.is_dir(), reason="real KITTI sample not present")
def test_height_fit_on_few_points_keeps_the_ground_labels_of_real_scans():
    """The fit on :data:`HEIGHT_FIT_POINTS` against a fit on 8,000 points scoring 4,000 (a
    second, heavier estimate of the same height): Patchwork++'s labels of the points in
    view agree to 0.1 % on every scan checked."""
    from flowmot.kitti import read_velodyne

    for path in sorted(REAL_SCANS.glob("*.bin"))[::10]:
        scan = read_velodyne(path)[:, :3]
        xyz = scan[expanded_fov_mask(scan)].astype(np.float64)
        heavy = fit_ground_plane_ransac(xyz[:: len(xyz) // 8000], sample_size=4000)[3]
        height = estimate_sensor_height(xyz)
        assert abs(height - heavy) < 0.1
        changed = ground_mask_patchwork(xyz) != ground_mask_patchwork(xyz, sensor_height=heavy)
        assert changed.mean() <= 0.001, path.name
