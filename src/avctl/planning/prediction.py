"""What a planner knows of the other road users: where each is now, and where it is expected.

A :class:`Prediction` answers ``over(t0, n, dt)``: every road user's pose at ``t0 + k dt`` for
``k < n`` (:class:`Futures`). :class:`RecordedFutures` is the prediction of recorded traffic (a
CommonRoad file's trajectories): known in advance, and held at constant velocity beyond its end
(a recording that ends at a stop line does not mean the car vanished). Traffic that reacts (SUMO)
cannot be known in advance: its prediction extrapolates the present.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from avctl.road.traffic import Traffic


@dataclass(frozen=True, eq=False)
class Futures:
    """The road users' poses over a horizon: one row a road user, one column a time (NaN where a
    user is not there: before its recording begins)."""

    ids: np.ndarray
    kinds: tuple[str, ...]
    length_m: np.ndarray
    width_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    v_mps: np.ndarray
    static: np.ndarray
    """Whether each is a static obstacle (a parked car, a barrier: it will not move off)."""

    def __len__(self) -> int:
        return int(self.ids.size)


class Prediction(Protocol):
    """The road users' expected poses."""

    def over(self, t0: float, n: int, dt: float) -> Futures:
        """Every road user at run times ``t0 + k dt``, ``k = 0 .. n-1``."""


class RecordedFutures:
    """Recorded trajectories, linearly interpolated between their states and held at constant
    velocity (speed and heading of the last state) beyond their end; a static obstacle is where it
    is at all times."""

    def __init__(self, traffic: Traffic) -> None:
        users = traffic.users
        self.ids = np.array([u.id for u in users], dtype=np.int64)
        self.kinds = tuple(u.kind for u in users)
        self.length = np.array([u.length_m for u in users], dtype=float)
        self.width = np.array([u.width_m for u in users], dtype=float)
        self._users = users
        steps = [np.diff(u.t_s) for u in users if u.t_s.size > 1]
        self.dt = float(min(float(np.min(d)) for d in steps)) if steps else 0.1
        end = max((float(u.t_s[-1]) for u in users), default=0.0)
        self.n_grid = int(round(end / self.dt)) + 1
        grid = np.arange(self.n_grid) * self.dt
        shape = (len(users), self.n_grid)
        self.x, self.y, self.psi, self.v = (np.full(shape, np.nan) for _ in range(4))
        self.first = np.zeros(len(users))
        self.last = np.zeros(len(users))
        self.static = np.array([u.t_s.size == 1 for u in users], dtype=bool)
        for i, u in enumerate(users):
            if u.t_s.size == 1:
                self.x[i], self.y[i], self.psi[i], self.v[i] = u.x_m[0], u.y_m[0], u.psi_rad[0], 0.0
                self.first[i], self.last[i] = -math.inf, math.inf
                continue
            inside = (grid >= u.t_s[0] - 1e-9) & (grid <= u.t_s[-1] + 1e-9)
            psi = np.unwrap(u.psi_rad)
            for out, values in ((self.x, u.x_m), (self.y, u.y_m), (self.psi, psi), (self.v, u.v_mps)):
                out[i, inside] = np.interp(grid[inside], u.t_s, values)
            self.first[i], self.last[i] = u.t_s[0], u.t_s[-1]

    def over(self, t0: float, n: int, dt: float) -> Futures:
        t = t0 + dt * np.arange(n)
        q = np.clip(t / self.dt, 0.0, self.n_grid - 1)
        k = np.minimum(np.floor(q).astype(np.int64), max(self.n_grid - 2, 0))
        w = q - k
        k1 = np.minimum(k + 1, self.n_grid - 1)

        def lerp(a: np.ndarray) -> np.ndarray:
            return a[:, k] * (1.0 - w) + a[:, k1] * w

        x, y, psi, v = lerp(self.x), lerp(self.y), lerp(self.psi), lerp(self.v)
        # Beyond a recording's end: on at its last speed and heading.
        after = t[None, :] > self.last[:, None] + 1e-9
        if after.any():
            i_last = np.clip(np.round(self.last / self.dt).astype(np.int64), 0, self.n_grid - 1)
            rows = np.arange(len(self.ids))
            xl, yl = self.x[rows, i_last], self.y[rows, i_last]
            pl, vl = self.psi[rows, i_last], self.v[rows, i_last]
            tau = np.maximum(t[None, :] - self.last[:, None], 0.0)
            x = np.where(after, xl[:, None] + vl[:, None] * np.cos(pl)[:, None] * tau, x)
            y = np.where(after, yl[:, None] + vl[:, None] * np.sin(pl)[:, None] * tau, y)
            psi = np.where(after, pl[:, None], psi)
            v = np.where(after, vl[:, None], v)
        before = t[None, :] < self.first[:, None] - 1e-9
        x = np.where(before, np.nan, x)
        return Futures(self.ids, self.kinds, self.length, self.width, x, y, psi, v, self.static)
