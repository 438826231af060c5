"""Other road users and the goal of a run: what a scenario knows of them, in plain data.

A :class:`Traffic` holds each road user's footprint and trajectory (one state per time step of
its source; a static obstacle has one state for all times). The controller's following policy
reads it at the current time (perfect perception: the scenario's own trajectories); the loop's
collision judge asks its ``collision`` test. A :class:`Goal` says when a run has reached what it was asked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class RoadUser:
    """One other road user: its kind, footprint and trajectory."""

    id: int
    kind: str
    """Its type, as the source names it ("car", "parkedVehicle", "pedestrian", ...)."""
    length_m: float
    width_m: float
    t_s: np.ndarray
    """Times of its states [s] (one entry for a static obstacle)."""
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    v_mps: np.ndarray

    def state(self, t: float) -> tuple[float, float, float, float] | None:
        """(x, y, psi, v) at time ``t`` (held between states), or None once its trajectory has
        ended, before it begins, or where its state is NaN (not there); a static obstacle is there
        at all times."""
        if self.t_s.size == 1:
            return float(self.x_m[0]), float(self.y_m[0]), float(self.psi_rad[0]), 0.0
        t0, t1, step = self._times
        if t < t0 - 1e-9 or t > t1 + 1e-9:
            return None
        i = self._index(t, step)
        x = float(self.x_m[i])
        if x != x:  # NaN: not there at that time (traffic that is simulated as the run goes)
            return None
        return x, float(self.y_m[i]), float(self.psi_rad[i]), float(self.v_mps[i])

    @cached_property
    def _times(self) -> tuple[float, float, float]:
        """(first time, last time, the time step where the times are evenly spaced, else 0) [s]."""
        steps = np.diff(self.t_s)
        even = steps.size > 0 and steps[0] > 0 and bool(np.all(np.abs(steps - steps[0]) < 1e-9))
        return float(self.t_s[0]), float(self.t_s[-1]), float(steps[0]) if even else 0.0

    def _index(self, t: float, step: float) -> int:
        """The last state at or before ``t`` (within its span): by arithmetic on an even grid (the
        loop asks every road user at every step), else by bisection."""
        last = self.t_s.size - 1
        if step <= 0.0:
            return max(min(int(np.searchsorted(self.t_s, t + 1e-9)) - 1, last), 0)
        i = max(min(int((t + 1e-9 - self.t_s[0]) / step), last), 0)
        if self.t_s[i] > t + 1e-9:  # rounding, at a state's own time
            return max(i - 1, 0)
        return i + 1 if i < last and self.t_s[i + 1] <= t + 1e-9 else i

    @property
    def vulnerable(self) -> bool:
        """A pedestrian or a cyclist: a target to stop for when it crosses the path."""
        return self.kind.lower() in ("pedestrian", "bicycle")


@dataclass(frozen=True)
class Traffic:
    """The other road users of a scenario, and the test of a collision with them."""

    users: tuple[RoadUser, ...] = ()
    collision: Callable[..., RoadUser | None] | None = None
    """``collision(t, x, y, psi, length, width, skip=frozenset())``: the road user a car's
    rectangle (centred at (x, y), heading psi) touches at time t, or None, leaving out the road
    users whose ids are in ``skip`` (commonroad-drivability-checker for CommonRoad scenarios)."""

    def __len__(self) -> int:
        return len(self.users)

    def at(self, t: float) -> list[tuple[RoadUser, tuple[float, float, float, float]]]:
        """The road users present at time ``t`` with their (x, y, psi, v)."""
        out = []
        for u in self.users:
            s = u.state(t)
            if s is not None:
                out.append((u, s))
        return out


def footprint(x: float, y: float, psi: float, length: float, width: float) -> np.ndarray:
    """The closed outline (5 x 2, first corner repeated) of a rectangle centred at (x, y) with
    heading ``psi``: a road user's or the car's footprint [m]."""
    c, s = math.cos(psi), math.sin(psi)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]]) * [0.5 * length, 0.5 * width]
    return np.column_stack([x + local[:, 0] * c - local[:, 1] * s, y + local[:, 0] * s + local[:, 1] * c])


@dataclass(frozen=True)
class Goal:
    """What the run is asked to reach, and by when.

    The goal is judged on the scenario's own clock: at its time steps ``k`` (run time
    ``(k - step0) dt_s``), as CommonRoad's solution checker judges a solution resampled on them.
    """

    reached: Callable[[int, float, float, float, float], bool]
    """``reached(k, x, y, psi, v)``: the goal's own test (position, time, speed, orientation) of
    the car's state at the scenario's time step ``k`` (position [m], heading [rad], speed [m/s])."""
    time_s: tuple[float, float] = (0.0, math.inf)
    """The time interval in which it must be reached, in run time [s]."""
    centre_xy: tuple[float, float] | None = None
    """A point of the goal region, for the speed that reaches it in time [m]."""
    description: str = ""
    speed_mps: tuple[float, float] | None = None
    """The goal's speed interval [m/s], if it has one."""
    has_position: bool = True
    """False for a goal of time alone (to be on the road then)."""
    s_m: float | None = None
    """Where along the reference path the goal region lies, when it lies on it [m]."""
    entry_s_m: float | None = None
    """Where along the reference path it enters the goal region, when it does [m]."""
    dt_s: float = 0.1
    """The scenario's time step [s]."""
    step0: int = 0
    """The scenario's time step at run time 0 (the planning problem's initial time step)."""
    extra: dict = field(default_factory=dict)

    def steps_between(self, t0: float, t1: float) -> range:
        """The scenario's time steps ``k`` whose run times lie in ``(t0, t1]`` [s] (``t0 < 0``:
        from run time 0 on)."""
        first = 0 if t0 < 0 else math.floor(t0 / self.dt_s + 1e-9) + 1
        last = math.floor(t1 / self.dt_s + 1e-9)
        return range(self.step0 + first, self.step0 + last + 1)

    def time_of(self, k: int) -> float:
        """The run time of the scenario's time step ``k`` [s]."""
        return (k - self.step0) * self.dt_s
