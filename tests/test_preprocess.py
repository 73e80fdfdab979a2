"""Expanded field of view and RANSAC ground labelling."""

from types import SimpleNamespace

import numpy as np
import pytest

from flowmot.errors import InputError
from flowmot.preprocess import (
    GROUND_METHODS,
    camera_half_fov_deg,
    expanded_fov_mask,
    fit_ground_plane_ransac,
    flow_input_points,
    ground_mask,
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
