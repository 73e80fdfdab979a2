"""Scripted pedestrians and cyclists (highway-env has none).

An agent moves at constant speed in a lane's own coordinates: along the lane
at a fixed lateral offset (a walker on the pavement, a cyclist on a cycle
path beside the road), or straight across it (a crossing pedestrian).
Traffic does not react to them; they are there so that the Pedestrian and
Cyclist categories exist in the data, as in KITTI.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.roadside import lane_headings, lane_points


@dataclass
class ScriptedAgent:
    """A pedestrian or cyclist on a fixed path (plane coordinates of highway-env).

    Attributes:
        track_id: stable id for the episode.
        category: "Pedestrian" or "Cyclist".
        size_lwh: (l, w, h) [m].
        shape: lidar_sim shape name.
        lane: the highway-env lane the path is defined on.
        s0: longitudinal start [m]; r0: lateral start [m] (+r is right of travel).
        speed: [m/s]; direction: +1 / -1 along (or across) the lane.
        across: walking across the lane instead of along it.
        t: time since the episode started [s].
    """

    track_id: int
    category: str
    size_lwh: np.ndarray
    shape: str
    lane: Any
    s0: float
    r0: float
    speed: float
    direction: float
    across: bool = False
    t: float = 0.0

    def lane_coordinates(self, t: float) -> tuple[float, float]:
        """(s, r) at time ``t``."""
        travelled = self.direction * self.speed * t
        if self.across:
            return self.s0, self.r0 + travelled
        return self.s0 + travelled, self.r0

    def pose_hw(self, t: float | None = None) -> tuple[np.ndarray, float]:
        """Centre (2,) and heading in highway-env plane coordinates at time ``t``."""
        s, r = self.lane_coordinates(self.t if t is None else t)
        centre = lane_points(self.lane, np.array([s]), r)[0]
        heading = float(lane_headings(self.lane, np.array([s]))[0])
        if self.across:
            heading += self.direction * np.pi / 2
        elif self.direction < 0:
            heading += np.pi
        return centre, heading

    def velocity_hw(self) -> np.ndarray:
        """Velocity (2,) [m/s] in plane coordinates, by a central difference of the path."""
        dt = 0.05
        a, _ = self.pose_hw(self.t - dt)
        b, _ = self.pose_hw(self.t + dt)
        return (b - a) / (2 * dt)

    def step(self, dt: float) -> None:
        """Advance the agent's clock."""
        self.t += dt


def draw_agent_speed(rng: np.random.Generator, spec: dict[str, Any]) -> float:
    """A speed [m/s] uniform in the type's ``speed`` range."""
    low, high = spec["speed"]
    return float(rng.uniform(low, high))
