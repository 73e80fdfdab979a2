"""Ground that is not level: a world-anchored sloped plane.

The ground height at world ``(x, y)`` is ``ground_z + slope_x x + slope_y y``. A ray
meets it in closed form, so ground points lie on it to float64 precision and, the ground
being static in the world, their scene flow is the ego motion only, exactly as for the
level plane. (Roughness, camber and curbs are not modelled here: see docs/lidar_sim.md.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lidar_sim.errors import LidarSimError


@dataclass(frozen=True)
class Terrain:
    """Slope of the ground [m/m] along world x and y."""

    slope_x: float = 0.0
    slope_y: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.slope_x) and np.isfinite(self.slope_y)):
            raise LidarSimError("terrain: slopes must be finite")
        if abs(self.slope_x) > 0.2 or abs(self.slope_y) > 0.2:
            raise LidarSimError("terrain: slopes must be within +/-0.2 m/m")

    def height(self, xy_world: np.ndarray, ground_z: float = 0.0) -> np.ndarray:
        """Ground height [m] at ``(N, 2)`` world points."""
        xy = np.asarray(xy_world, np.float64)
        return ground_z + self.slope_x * xy[:, 0] + self.slope_y * xy[:, 1]

    def plane(self, ground_z: float = 0.0) -> tuple[np.ndarray, float]:
        """The ground as ``n . p = offset``: unit normal (3,) (world, pointing up), offset."""
        n = np.array([-self.slope_x, -self.slope_y, 1.0])
        norm = float(np.linalg.norm(n))
        return n / norm, float(ground_z) / norm
