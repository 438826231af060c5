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

    def __post_init__(self) -> None:
        # Files repeat a time step (a prediction that starts at the initial state's step) or list
        # states out of order: the states in time order, the first of each time kept (the initial
        # state, as commonroad-io's ``state_at_time`` gives it).
        t = np.asarray(self.t_s, dtype=float)
        if t.size > 1 and not np.all(np.diff(t) > 0):
            order = np.argsort(t, kind="stable")
            keep = order[np.concatenate([[True], np.diff(t[order]) > 1e-9])]
            for name in ("t_s", "x_m", "y_m", "psi_rad", "v_mps"):
                object.__setattr__(self, name, np.asarray(getattr(self, name))[keep])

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

    live_ids: frozenset[int] = frozenset()
    """Road users whose states are written as the run goes (co-simulated traffic): read afresh at
    every call, never from :meth:`snapshot`'s table."""

    def __len__(self) -> int:
        return len(self.users)

    def at(self, t: float) -> list[tuple[RoadUser, tuple[float, float, float, float]]]:
        """The road users present at time ``t`` with their (x, y, psi, v)."""
        which, states = self.snapshot(t)
        return [(self.users[i], tuple(map(float, s))) for i, s in zip(which, states.T, strict=True)]  # type: ignore[misc]

    def snapshot(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The road users present at time ``t`` (their places in ``users``, in order) and their
        states as rows x, y, psi, v (4 x n), as :meth:`RoadUser.state` gives them: the recorded ones
        read off one table at once (the loop asks at every step, for tens of parked cars), the
        others one by one."""
        table = self._table
        k = table.column(t)
        now = table.states[k]
        idx = np.flatnonzero(table.there[k] & (table.first <= t + 1e-9) & (table.last >= t - 1e-9))
        which, states = table.pos[idx], now[:, idx]
        rest = [(i, s) for i, u in zip(table.others_pos, table.others, strict=True) if (s := u.state(t)) is not None]
        if rest:
            which = np.concatenate([which, [i for i, _ in rest]])
            states = np.hstack([states, np.array([s for _, s in rest], dtype=float).T])
            order = np.argsort(which, kind="stable")
            which, states = which[order], states[:, order]
        return which, states

    @cached_property
    def sizes(self) -> np.ndarray:
        """The road users' lengths and widths (2 x n) [m]."""
        return np.array([[u.length_m for u in self.users], [u.width_m for u in self.users]]).reshape(2, -1)

    @cached_property
    def _table(self) -> _Table:
        return _Table.of(self.users, self.live_ids)


TABLE_MAX_CELLS = 4_000_000
"""The largest table (road users x time steps) :class:`_Table` builds (128 MB of states); road
users past it are read one by one."""


@dataclass(frozen=True)
class _Table:
    """Recorded road users on one even time grid (``t0 + k step``; NaN where a user is not there;
    a static obstacle, one state, in every column), and the road users read one by one instead:
    co-simulated ones, and those whose times are not on the grid."""

    pos: np.ndarray
    """The tabled road users' places in the traffic's order."""
    others: list[RoadUser]
    others_pos: list[int]
    t0: float
    step: float
    states: np.ndarray
    """Their states (columns x 4 (x, y, psi, v) x road users)."""
    there: np.ndarray
    """Where their states are known (columns x road users)."""
    first: np.ndarray
    last: np.ndarray

    @staticmethod
    def of(users: tuple[RoadUser, ...], live: frozenset[int]) -> _Table:
        moving = [u for u in users if u.id not in live and u.t_s.size > 1 and u._times[2] > 0.0]
        step = min((u._times[2] for u in moving), default=1.0)
        t0 = min((float(u.t_s[0]) for u in moving), default=0.0)

        def on_grid(u: RoadUser) -> bool:
            if u.t_s.size == 1:  # a static obstacle (one with no position is asked one by one)
                return bool(np.isfinite(u.x_m[0]))
            if u._times[2] <= 0.0 or abs(u._times[2] - step) > 1e-9:
                return False
            return bool(np.all(np.abs(u.t_s - t0 - step * np.round((u.t_s - t0) / step)) < 1e-9))

        tabled = [u.id not in live and on_grid(u) for u in users]
        kept = [u for u, keep in zip(users, tabled, strict=True) if keep]
        n = 1 + max((round((float(u.t_s[-1]) - t0) / step) for u in kept if u.t_s.size > 1), default=0)
        if len(kept) * n > TABLE_MAX_CELLS:
            kept, tabled = [], [False] * len(users)
        pos = np.flatnonzero(tabled)
        others_pos = [i for i, keep in enumerate(tabled) if not keep]
        states = np.full((n, 4, len(kept)), np.nan)
        first, last = np.full(len(kept), -math.inf), np.full(len(kept), math.inf)
        for i, u in enumerate(kept):
            if u.t_s.size == 1:
                states[:, :, i] = (u.x_m[0], u.y_m[0], u.psi_rad[0], 0.0)
                continue
            j = np.round((u.t_s - t0) / step).astype(np.int64)
            states[j, :, i] = np.column_stack([u.x_m, u.y_m, u.psi_rad, u.v_mps])
            first[i], last[i] = float(u.t_s[0]), float(u.t_s[-1])
        there = np.isfinite(states[:, 0, :])
        return _Table(pos, [users[i] for i in others_pos], others_pos, t0, step, states, there, first, last)

    def column(self, t: float) -> int:
        """The grid column held at ``t`` (the last at or before it), clamped to the grid: before
        or past it, ``first`` and ``last`` leave only the static obstacles."""
        k = math.floor((t + 1e-9 - self.t0) / self.step)
        return min(max(k, 0), self.states.shape[0] - 1)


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
    exit_s_m: float | None = None
    """... and where it leaves it again [m]."""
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
