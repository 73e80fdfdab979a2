"""Traffic signals for highway-env traffic (highway-env has none): fixed-time two-phase
plans and a stop-line controller on its IDM vehicles.

A junction's plan alternates the main street's green and the cross street's green, each
followed by amber and an all-red clearance. A :class:`StopLine` sits on an approach lane
``s_stop`` metres along it; while its light is red, or amber and the vehicle can still stop
comfortably, every IDM vehicle on that lane whose front bumper has not reached the line
treats the line as a standing obstacle with IDM's own gap law (Treiber, Hennecke and
Helbing 2000): it slows, queues behind it come from IDM's car following, and it waits
``STOP_GAP`` metres before the line. A vehicle already over the line drives on.

:class:`SignalRoad` is highway-env's :class:`~highway_env.road.road.Road` with the signals
applied after every vehicle has decided (``act``) and its own clock (``step``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle

from flowmot.errors import InputError

GREEN, AMBER, RED = "green", "amber", "red"
MAIN, CROSS = 0, 1  # the two signal groups of a junction
STOP_GAP = 1.0  # [m] bumper to line when stopped


@dataclass(frozen=True)
class SignalPlan:
    """A fixed-time two-phase plan [s]: main green, amber, all red, cross green, amber,
    all red; ``offset`` shifts the cycle's start (junctions are not coordinated)."""

    main_green: float
    cross_green: float
    amber: float
    all_red: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ("main_green", "cross_green"):
            if not getattr(self, name) > 0:
                raise InputError(f"signal {name} must be > 0 s, got {getattr(self, name)!r}")
        for name in ("amber", "all_red"):
            if not getattr(self, name) >= 0:
                raise InputError(f"signal {name} must be >= 0 s, got {getattr(self, name)!r}")

    @property
    def cycle(self) -> float:
        """Length of one cycle [s]."""
        return self.main_green + self.cross_green + 2 * (self.amber + self.all_red)

    def green_start(self, group: int) -> float:
        """Start of the group's green within the cycle [s] (before the offset)."""
        return 0.0 if group == MAIN else self.main_green + self.amber + self.all_red

    def green_length(self, group: int) -> float:
        """The group's green [s]."""
        return self.main_green if group == MAIN else self.cross_green

    def wait_for_green(self, group: int, t: float) -> float:
        """Seconds from ``t`` to the next start of the group's green (0 at its start)."""
        return (self.green_start(group) - (t + self.offset)) % self.cycle

    def green_left(self, group: int, t: float) -> float:
        """Seconds of the group's green left at ``t`` (0 when it is not green)."""
        local = (t + self.offset - self.green_start(group)) % self.cycle
        return max(0.0, self.green_length(group) - local)

    def state(self, group: int, t: float) -> str:
        """``green``, ``amber`` or ``red`` of a signal group at time ``t`` [s]."""
        first = self.green_length(group)
        local = (t + self.offset - self.green_start(group)) % self.cycle
        if local < first:
            return GREEN
        if local < first + self.amber:
            return AMBER
        return RED


@dataclass(frozen=True)
class StopLine:
    """Where an approach lane stops: highway-env lane index, the line's position along the
    lane [m], the junction's plan and the lane's signal group."""

    lane_index: tuple
    s_stop: float
    plan: SignalPlan
    group: int


def stop_acceleration(vehicle: Any, gap: float) -> float:
    """IDM acceleration [m/s^2] of ``vehicle`` towards a standing obstacle ``gap`` metres
    ahead of its front bumper (IDM's desired gap with the line's jam distance
    :data:`STOP_GAP`, the vehicle's own IDM constants and target speed)."""
    speed = max(float(vehicle.speed), 0.0)
    target = max(float(getattr(vehicle, "target_speed", speed) or 0.0), 0.1)
    if vehicle.lane is not None and vehicle.lane.speed_limit is not None:
        target = max(min(target, float(vehicle.lane.speed_limit)), 0.1)
    a_max = float(vehicle.COMFORT_ACC_MAX)
    brake = -float(vehicle.COMFORT_ACC_MIN)
    desired = STOP_GAP + speed * float(vehicle.TIME_WANTED) + speed * speed / (
        2 * np.sqrt(a_max * brake))
    free = 1.0 - (speed / target) ** float(vehicle.DELTA)
    return a_max * (free - (desired / max(gap, 1e-3)) ** 2)


def must_stop(state: str, speed: float, gap: float, comfortable: float) -> bool:
    """Red: stop. Amber: stop when the line is beyond the comfortable stopping distance
    ``v^2 / (2 b)`` (else drive through). Green: go."""
    if state == RED:
        return True
    if state == AMBER:
        return gap > speed * speed / (2 * comfortable)
    return False


class SignalRoad(Road):
    """highway-env road whose IDM vehicles obey :attr:`stop_lines` (see module doc).

    Vehicles that are not IDM vehicles (highway-env's RL vehicle, a constant-speed ego)
    are left alone: the policy, not the controller, must stop them.
    """

    def __init__(self, *args: Any, stop_lines: tuple[StopLine, ...] = (), **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.stop_lines = tuple(stop_lines)
        self.clock = 0.0  # [s] since the road was made
        self.junctions: tuple = ()  # the scenario's junctions, for whoever needs them
        self._by_lane: dict[tuple, list[StopLine]] = {}
        for line in sorted(self.stop_lines, key=lambda line: line.s_stop):
            self._by_lane.setdefault(line.lane_index, []).append(line)

    def next_line(self, vehicle: Any) -> tuple[StopLine | None, float]:
        """The first stop line ahead of a vehicle's front bumper on its lane and the gap
        to it [m] (None, inf when there is none)."""
        lines = self._by_lane.get(vehicle.lane_index, ())
        if not lines:
            return None, float("inf")
        front = vehicle.lane.local_coordinates(vehicle.position)[0] + vehicle.LENGTH / 2
        for line in lines:
            if line.s_stop > front:
                return line, line.s_stop - front
        return None, float("inf")

    def state(self, line: StopLine) -> str:
        """The light of a stop line now."""
        return line.plan.state(line.group, self.clock)

    def act(self) -> None:
        super().act()
        for vehicle in self.vehicles:
            if not isinstance(vehicle, IDMVehicle) or vehicle.crashed:
                continue
            line, gap = self.next_line(vehicle)
            if line is None:
                continue  # over the last line: drive on
            if must_stop(self.state(line), float(vehicle.speed), gap,
                         -float(vehicle.COMFORT_ACC_MIN)):
                limit = stop_acceleration(vehicle, gap)
                vehicle.action["acceleration"] = float(np.clip(
                    min(vehicle.action["acceleration"], limit), -vehicle.ACC_MAX,
                    vehicle.ACC_MAX))

    def step(self, dt: float) -> None:
        super().step(dt)
        self.clock += dt
