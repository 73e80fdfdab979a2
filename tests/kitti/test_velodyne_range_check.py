"""``read_velodyne``'s one-pass range check: what it lets through must be what the per-row
coordinate check lets through."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot import kitti
from flowmot.errors import KittiFormatError


def _scan(tmp_path, row):
    points = np.random.default_rng(0).uniform(-50, 50, (100, 4)).astype(np.float32)
    points[:, 3] = 0.5
    points[37] = row
    path = tmp_path / "000000.bin"
    points.tofile(path)
    return path, points


def test_a_large_reflectance_is_not_a_bad_coordinate(tmp_path):
    path, points = _scan(tmp_path, [1.0, 2.0, 3.0, 5e4])  # beyond the range, but not xyz
    np.testing.assert_array_equal(kitti.read_velodyne(path), points)


@pytest.mark.parametrize("row, message", [
    ([1.0, 2e4, 3.0, 0.5], "point 37 has a coordinate"),
    ([1.0, 2.0, -3e38, 0.5], "point 37 has a coordinate"),
    ([1.0, 2.0, 3.0, np.nan], "point 37 has a non-finite value"),
    ([np.inf, 2.0, 3.0, 0.5], "point 37 has a non-finite value"),
])
def test_out_of_range_or_non_finite_rows_are_named(tmp_path, row, message):
    path, _ = _scan(tmp_path, row)
    with pytest.raises(KittiFormatError, match=message):
        kitti.read_velodyne(path)
