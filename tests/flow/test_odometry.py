"""Ego motion as odometry: constant-velocity registration over a sequence, the per-pair
path, and jump detection, on synthetic streets with known poses."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.flow.odometry import Odometry, OdometrySettings
from tests.flow.test_icp import _world

pytest.importorskip("kiss_icp")


def _drive(positions: list[float], seed: int = 0) -> list[np.ndarray]:
    """Scans of one static street from ego positions along x (independent samplings)."""
    rng = np.random.default_rng(seed)
    return [(_world(rng) - [x, 0.0, 0.0]).astype(np.float32) for x in positions]


def _run(odometry: Odometry, scans: list[np.ndarray]) -> tuple[list[np.ndarray], list[str]]:
    poses, status = [], []
    for a, b in zip(scans[:-1], scans[1:], strict=True):
        pose, ok = odometry.register(a, b)
        assert ok
        poses.append(pose)
        status.append(odometry.last_status)
    return poses, status


def test_a_sequence_is_registered_as_odometry_from_the_previous_motion():
    xs = [0.0, 1.3, 2.6, 3.9, 5.2]
    poses, status = _run(Odometry(planar=True), _drive(xs))
    assert status == ["per-pair"] + ["odometry"] * 3
    for pose, step in zip(poses, np.diff(xs), strict=True):
        np.testing.assert_allclose(pose[:2, 3], [-step, 0.0], atol=0.03)
        assert abs(np.degrees(np.arctan2(pose[1, 0], pose[0, 0]))) < 0.2


def test_a_pair_after_a_gap_resumes_the_chain_from_the_last_motion():
    # The pair (2.4 -> 3.6) never reaches the odometry (its flow came from a cache).
    xs = [0.0, 1.2, 2.4, 3.6, 4.8, 6.0]
    scans = _drive(xs)
    odometry = Odometry(planar=True)
    for a, b in ((0, 1), (1, 2), (3, 4), (4, 5)):
        pose, ok = odometry.register(scans[a], scans[b])
        assert ok
        np.testing.assert_allclose(pose[:2, 3], [xs[a] - xs[b], 0.0], atol=0.03)
        status = {(0, 1): "per-pair", (3, 4): "resumed"}.get((a, b), "odometry")
        assert odometry.last_status == status


def test_after_a_reset_a_pair_is_registered_per_pair():
    scans = _drive([0.0, 1.0, 2.0])
    odometry = Odometry(planar=True)
    odometry.register(scans[0], scans[1])
    odometry.reset()
    pose, ok = odometry.register(scans[0], scans[2])
    assert ok and odometry.last_status == "per-pair"
    np.testing.assert_allclose(pose[:2, 3], [-2.0, 0.0], atol=0.03)


def test_a_lone_pair_after_a_sequence_is_registered_per_pair():
    # After 1.2 m steps, a pair elsewhere on the street (no pair skipped before it) and
    # the two halves of one scan (the identity test's resampled pair): both per pair.
    xs = [0.0, 1.2, 2.4]
    scans = _drive(xs + [20.0, 25.0])
    odometry = Odometry(planar=True)
    _run(odometry, scans[:3])
    pose, ok = odometry.register(scans[3], scans[4])
    assert ok and odometry.last_status == "per-pair"
    np.testing.assert_allclose(pose[:2, 3], [-5.0, 0.0], atol=0.03)
    half = len(scans[1]) // 2
    _run(odometry, scans[:3])
    pose, ok = odometry.register(scans[1][:half], scans[1][half:])
    assert ok and odometry.last_status == "per-pair"
    np.testing.assert_allclose(pose[:2, 3], [0.0, 0.0], atol=0.1)  # half-density clouds


def test_a_jump_is_detected_by_its_residual_and_the_sequence_goes_on():
    # Frames dropped after 3.6 m (5 m of travel); a tight threshold (as after a steady
    # drive) keeps
    # the constant-velocity start from reaching the true step: it lands on an alias.
    xs = [0.0, 1.2, 2.4, 3.6, 8.6, 9.8]
    odometry = Odometry(OdometrySettings(initial_threshold=0.3), planar=True)
    poses, status = _run(odometry, _drive(xs))
    assert status == ["per-pair", "odometry", "odometry", "reinitialised", "odometry"]
    for pose, step in zip(poses, np.diff(xs), strict=True):
        np.testing.assert_allclose(pose[:2, 3], [-step, 0.0], atol=0.03)


def test_unrelated_clouds_fail_and_the_next_pair_starts_afresh():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(500, 3)).astype(np.float32)
    b = (rng.normal(size=(500, 3)) + [40.0, 40.0, 0.0]).astype(np.float32)
    odometry = Odometry(planar=True)
    pose, ok = odometry.register(a, b)
    assert not ok and odometry.last_status == "failed" and (pose == np.eye(4)).all()
    scans = _drive([0.0, 1.0])
    odometry.register(b, scans[0])
    pose, ok = odometry.register(scans[0], scans[1])
    assert ok and odometry.last_status == "per-pair"
    np.testing.assert_allclose(pose[:2, 3], [-1.0, 0.0], atol=0.03)


def _traffic(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` points on car-sized boxes at random places on the road (a new draw each scan:
    nothing of it matches the next scan, as traffic seen by a ground-free cloud)."""
    from tests.flow.test_icp import _box

    cars = [_box(rng, [rng.uniform(5, 45), rng.uniform(-4, 4), 0.0], n // 10) for _ in range(10)]
    return np.concatenate(cars)


def _busy_drive(positions: list[float]) -> list[np.ndarray]:
    """:func:`_drive` with traffic: every other scan holds twice as much of it."""
    rng = np.random.default_rng(1)
    return [np.concatenate([s, _traffic(rng, 8000 if k % 2 else 3000)]).astype(np.float32)
            for k, s in enumerate(_drive(positions))]


def test_a_residual_that_swings_with_the_traffic_raises_no_jump():
    # The static share of a pair swings between ~0.5 and ~0.7 (a pair at ~0.7x the one
    # before), as on a simulated two-way road: no pair is flagged.
    xs = [0.0, 1.2, 2.4, 3.6, 4.8, 6.0, 7.2]
    odometry = Odometry(planar=True)
    poses, status = _run(odometry, _busy_drive(xs))
    assert status == ["per-pair"] + ["odometry"] * 5
    for pose, step in zip(poses, np.diff(xs), strict=True):
        np.testing.assert_allclose(pose[:2, 3], [-step, 0.0], atol=0.05)
    # The same traffic with frames dropped after 3.6 m (5 m of travel): that pair, and
    # only it, is flagged, and the steps after it are odometry again.
    xs = [0.0, 1.2, 2.4, 3.6, 8.6, 9.8, 11.0]
    odometry = Odometry(OdometrySettings(initial_threshold=0.3), planar=True)
    poses, status = _run(odometry, _busy_drive(xs))
    assert status == ["per-pair", "odometry", "odometry", "reinitialised", "odometry",
                      "odometry"]
    for pose, step in zip(poses, np.diff(xs), strict=True):
        np.testing.assert_allclose(pose[:2, 3], [-step, 0.0], atol=0.05)


@pytest.mark.parametrize("planar", [False, True])
def test_plane_rows_are_numpys_residuals_and_jacobian_bit_for_bit(planar):
    """The refinement's residuals and Jacobian rows from one numba pass equal the numpy
    expressions they stand for, bit for bit and in the same memory layout (the normal
    equations' BLAS products depend on it)."""
    from flowmot.flow.odometry import _plane_rows

    rng = np.random.default_rng(1)
    moved = rng.normal(size=(400, 3)) * 30
    dst = moved + rng.normal(size=(400, 3)) * 0.2
    normals = rng.normal(size=(400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    planarity = rng.uniform(0, 1, 400)
    j = rng.permutation(400)
    d = np.where(rng.uniform(size=400) < 0.2, np.inf, rng.uniform(0, 0.5, 400))
    r, jac, cols = _plane_rows(moved, d, j, planarity, normals, dst, 0.3, planar)
    ok = np.isfinite(d)
    ok[ok] &= planarity[j[ok]] > 0.3
    p, n, q = moved[ok], normals[j[ok]], dst[j[ok]]
    want = np.hstack([np.cross(p, n), n])
    if planar:
        want, jac = want[:, [2, 3, 4, 5]], cols.T
    np.testing.assert_array_equal(r, ((p - q) * n).sum(1))
    np.testing.assert_array_equal(jac, want)
    assert jac.flags["C_CONTIGUOUS"] == want.flags["C_CONTIGUOUS"]


def test_the_odometry_keeps_the_degrees_of_freedom_it_is_built_with():
    assert not Odometry().planar and not Odometry(planar=False).planar
    assert Odometry(planar=True).planar
