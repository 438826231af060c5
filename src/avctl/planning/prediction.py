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
from numba import njit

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
        # Each row held at its recording's ends, so that a last state between two grid times does
        # not read a NaN column after it; ``_sample`` says what lies outside (NaN states stay NaN).
        self.x, self.y, self.psi, self.v = (np.full(shape, np.nan) for _ in range(4))
        self.first = np.zeros(len(users))
        self.last = np.zeros(len(users))
        self.static = np.array([u.t_s.size == 1 for u in users], dtype=bool)
        for i, u in enumerate(users):
            if u.t_s.size == 1:
                self.x[i], self.y[i], self.psi[i], self.v[i] = u.x_m[0], u.y_m[0], u.psi_rad[0], 0.0
                self.first[i], self.last[i] = -math.inf, math.inf
                continue
            psi = np.unwrap(u.psi_rad)
            for out, values in ((self.x, u.x_m), (self.y, u.y_m), (self.psi, psi), (self.v, u.v_mps)):
                out[i] = np.interp(grid, u.t_s, values)
            self.first[i], self.last[i] = u.t_s[0], u.t_s[-1]
        # Each one's last state and velocity, which it holds beyond its recording's end.
        i_last = np.clip(np.round(np.where(self.static, 0.0, self.last) / self.dt).astype(np.int64), 0, self.n_grid - 1)
        x_end, y_end, psi_end, v_end = (a[np.arange(len(users)), i_last] for a in (self.x, self.y, self.psi, self.v))
        self.end = np.array([x_end, y_end, psi_end, v_end, v_end * np.cos(psi_end), v_end * np.sin(psi_end)])

    def over(self, t0: float, n: int, dt: float) -> Futures:
        x, y, psi, v = self.sample(np.arange(len(self.ids)), (t0 + dt * np.arange(n))[None, :])
        return Futures(self.ids, self.kinds, self.length, self.width, x, y, psi, v, self.static)

    def sample(self, rows: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Road users ``rows``' (x, y, psi, v) at run times ``t`` (one row of times each, or one
        row for all), NaN before a recording begins, held at constant velocity beyond its end."""
        table = (self.x, self.y, self.psi, self.v)
        return _sample(*table, self.first, self.last, self.end, self.dt, np.asarray(rows, np.int64),
                       np.atleast_2d(np.asarray(t, float)))  # fmt: skip


@njit(cache=True)
def _sample(tx, ty, tpsi, tv, first, last, end, grid_dt, rows, t):  # type: ignore[no-untyped-def]
    """:meth:`RecordedFutures.sample` in one pass: linear between the grid's columns, on at the
    last velocity (``end``: x, y, psi, v, v cos psi, v sin psi) after the recording, NaN before."""
    n_rows, n = rows.shape[0], t.shape[1]
    n_grid = tx.shape[1]
    x, y, psi, v = np.empty((n_rows, n)), np.empty((n_rows, n)), np.empty((n_rows, n)), np.empty((n_rows, n))
    for a in range(n_rows):
        i, ta = rows[a], min(a, t.shape[0] - 1)
        for k in range(n):
            tk = t[ta, k]
            if tk < first[i] - 1e-9:
                x[a, k] = y[a, k] = psi[a, k] = v[a, k] = np.nan
            elif tk > last[i] + 1e-9:
                tau = tk - last[i]
                x[a, k] = end[0, i] + end[4, i] * tau
                y[a, k] = end[1, i] + end[5, i] * tau
                psi[a, k], v[a, k] = end[2, i], end[3, i]
            else:
                q = min(max(tk / grid_dt, 0.0), n_grid - 1.0)
                c = min(int(math.floor(q)), max(n_grid - 2, 0))
                c1 = min(c + 1, n_grid - 1)
                w = q - c
                x[a, k] = tx[i, c] * (1.0 - w) + tx[i, c1] * w
                y[a, k] = ty[i, c] * (1.0 - w) + ty[i, c1] * w
                psi[a, k] = tpsi[i, c] * (1.0 - w) + tpsi[i, c1] * w
                v[a, k] = tv[i, c] * (1.0 - w) + tv[i, c1] * w
    return x, y, psi, v


PRESENT_ACCEL_MPS2 = (-9.0, 4.0)
"""The range of the accelerations :class:`PresentFutures` extrapolates [m/s^2]."""
BEHIND_LATERAL_M = 2.0
"""A road user within this of our car's line, behind it, is behind it in its lane [m]."""


class PresentFutures:
    """What a planner can know of traffic that reacts (SUMO): each road user's present pose and its
    present acceleration (from its state ``history_s`` ago), held over the horizon along its present
    heading until it stands (constant acceleration; it never reverses); a static obstacle where it
    is. Nothing of the simulated future is read: a road user goes on as it goes now.

    A road user behind our car in its lane is not extrapolated to speed up into it (see ``ego``).
    Its heading is held: extrapolating its turn rate as well (for up to a quarter turn) made cars
    changing lanes in USA_US101's jam swerve into ours, which missed its goal's window.

    Measured on DEU_Flensburg: at constant velocity our car, 12 m behind a car braking at 4.5 m/s^2
    to a stop, saw it stop 0.5 s too late and ran into it; at constant acceleration it stops behind.
    On USA_Peach, a car standing behind ours and starting with it was extrapolated into it: no plan
    was free of collision for the first 1.2 s, and the goal's instant was missed.
    """

    def __init__(self, traffic: Traffic, history_s: float = 0.1) -> None:
        self.traffic, self.history_s = traffic, history_s
        self.ego: tuple[float, float, float] | None = None
        """Our car's (x, y, heading) now, set by the loop: a road user behind it, going its way, is
        not extrapolated to speed up into it (it sees our car, as SUMO's drivers do)."""

    def _in_lane(self, x0: np.ndarray, y0: np.ndarray, psi0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which road users are within a lane's width of our car's line, heading its way: (behind
        it, ahead of it)."""
        if self.ego is None:
            none = np.zeros(x0.shape[0], dtype=bool)
            return none, none
        ex, ey, epsi = self.ego
        c, s = math.cos(epsi), math.sin(epsi)
        lon = (x0[:, 0] - ex) * c + (y0[:, 0] - ey) * s
        lat = -(x0[:, 0] - ex) * s + (y0[:, 0] - ey) * c
        in_lane = (np.abs(lat) < BEHIND_LATERAL_M) & (np.cos(psi0[:, 0] - epsi) > math.cos(math.pi / 4))
        return in_lane & (lon < 0.0), in_lane & (lon >= 0.0)

    def _behind(self, x0: np.ndarray, y0: np.ndarray, psi0: np.ndarray) -> np.ndarray:
        """Which road users are behind our car, within a lane's width of its line, heading its way."""
        return self._in_lane(x0, y0, psi0)[0]

    def over(self, t0: float, n: int, dt: float) -> Futures:
        return self._extrapolated(t0, n, dt)[0]

    def _extrapolated(self, t0: float, n: int, dt: float) -> tuple[Futures, np.ndarray]:
        """The futures, and which road users are behind our car (:meth:`_behind`)."""
        now = self.traffic.at(t0)
        m = len(now)
        tau = (dt * np.arange(n))[None, :]
        x0, y0, psi0, v0 = (np.array([s[j] for _, s in now], dtype=float).reshape(m, 1) for j in range(4))
        static = np.array([u.t_s.size == 1 for u, _ in now], dtype=bool)
        before = [u.state(t0 - self.history_s) if t0 >= self.history_s else None for u, _ in now]
        v_before = np.array([v0[i, 0] if b is None else b[3] for i, b in enumerate(before)], dtype=float)
        a0 = np.clip((v0[:, 0] - v_before) / self.history_s, *PRESENT_ACCEL_MPS2).reshape(m, 1)
        v0 = np.where(static[:, None], 0.0, v0)
        a0 = np.where(static[:, None] | (v0 <= 0.0), 0.0, a0)
        behind = self._behind(x0, y0, psi0)
        a0 = np.where(behind[:, None], np.minimum(a0, 0.0), a0)
        # Constant acceleration until it stands: distance v0 tau + a tau^2 / 2, capped at the stop.
        stop = np.where(a0 < 0.0, v0 / np.maximum(-a0, 1e-9), np.inf)
        reach = np.minimum(tau, stop)
        dist = v0 * reach + 0.5 * a0 * reach**2
        v = np.maximum(v0 + a0 * reach, 0.0)
        x = x0 + dist * np.cos(psi0)
        y = y0 + dist * np.sin(psi0)
        return Futures(
            np.array([u.id for u, _ in now], dtype=np.int64), tuple(u.kind for u, _ in now),
            np.array([u.length_m for u, _ in now], dtype=float), np.array([u.width_m for u, _ in now], dtype=float),
            x, y, np.broadcast_to(psi0, (m, n)).copy(), v, static,
        ), behind  # fmt: skip


INTENT_LEAD_S = 1.0
"""How far ahead of the present :class:`IntentFutures` looks for where a road user is on its recording [s]."""
INTENT_SAME_PLACE_M = 0.05
"""Recorded states this close to the nearest one are one place (where it stood) [m]."""


class IntentFutures(PresentFutures):
    """What a planner knows of traffic that reacts, with the file's recordings as its drivers'
    intentions: a road user whose recording still runs goes on as recorded *from where it is now*.

    For each such road user, the moment ``t*`` of its recording that passes nearest its present
    position (of a place it stood at, the moment nearest now; no later than ``INTENT_LEAD_S``
    ahead) says how far along its recording it is: ahead of it, or behind after braking for our car. Its predicted
    poses are the recording's from ``t*`` on, shifted by its present offset from it. The recording
    is what the file says each driver meant to do; nothing of the simulated future is read. Road
    users without a recording, or past its end, and those behind our car in its lane (they see our
    car: a recording that drives through it is not what they will do), are extrapolated as
    :class:`PresentFutures` does.

    Measured on USA_Peach (a left turn in a busy junction, the goal an instant 5.2 s in): with the
    present extrapolated alone, oncoming cars that the recording has stop at the junction were
    predicted through our car's turn, it waited, and missed the instant; with their intentions, it
    turns in time.
    """

    def __init__(self, traffic: Traffic, recorded: Traffic, history_s: float = 0.1) -> None:
        super().__init__(traffic, history_s)
        self.recording = RecordedFutures(recorded)
        self.row = {int(i): j for j, i in enumerate(self.recording.ids)}

    def over(self, t0: float, n: int, dt: float) -> Futures:
        fut, behind = self._extrapolated(t0, n, dt)
        rec = self.recording
        rows = np.array([self.row.get(int(u), -1) for u in fut.ids], dtype=np.int64)
        i = np.flatnonzero((rows >= 0) & ~fut.static & ~behind)
        j = rows[i]
        running = (rec.first[j] - 1e-9 <= t0) & (t0 <= rec.last[j] + 1e-9)
        i, j = i[running], j[running]
        k_end = min(int(math.floor((t0 + INTENT_LEAD_S) / rec.dt + 1e-9)), rec.n_grid - 1) + 1
        t_grid = np.arange(k_end) * rec.dt
        outside = (t_grid < rec.first[j, None] - 1e-9) | (t_grid > rec.last[j, None] + 1e-9)
        px, py = (np.where(outside, np.nan, a[j, :k_end]) for a in (rec.x, rec.y))  # each recording's own span
        d2 = (px - fut.x_m[i, :1]) ** 2 + (py - fut.y_m[i, :1]) ** 2
        known = np.isfinite(d2).any(axis=1)
        i, j, px, py, d2 = i[known], j[known], px[known], py[known], d2[known]
        if i.size == 0:
            return fut
        r = np.arange(i.size)
        best = np.nanargmin(d2, axis=1)
        same = (px - px[r, best][:, None]) ** 2 + (py - py[r, best][:, None]) ** 2 <= INTENT_SAME_PLACE_M**2
        at = t_grid[np.argmin(np.where(same, np.abs(t_grid - t0), np.inf), axis=1)]  # nearest now
        x, y, psi, v = rec.sample(j, at[:, None] + dt * np.arange(n))
        ahead = self._in_lane(fut.x_m[i, :1], fut.y_m[i, :1], fut.psi_rad[i, :1])[1]
        if ahead.any():  # no quicker along its intended path than it goes now
            k = i[ahead]
            x[ahead], y[ahead], psi[ahead], v[ahead] = _paced(x[ahead], y[ahead], psi[ahead], v[ahead], fut.x_m[k],
                                                              fut.y_m[k], fut.v_mps[k])  # fmt: skip
        fut.x_m[i] = x + (fut.x_m[i, :1] - x[:, :1])
        fut.y_m[i] = y + (fut.y_m[i, :1] - y[:, :1])
        fut.psi_rad[i], fut.v_mps[i] = psi, v
        return fut


def _paced(x: np.ndarray, y: np.ndarray, psi: np.ndarray, v: np.ndarray, px: np.ndarray, py: np.ndarray,
           pv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Recorded futures (rows of poses and speeds) slowed to the pace of their present
    extrapolation (``px``, ``py``, ``pv``): along the recorded path, no farther at each step than
    the extrapolation has come."""
    x, y, psi, v = x.copy(), y.copy(), psi.copy(), v.copy()
    for r in range(x.shape[0]):
        s_rec = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x[r]), np.diff(y[r])))])
        s_now = np.hypot(px[r] - px[r, 0], py[r] - py[r, 0])
        s = np.minimum(s_rec, s_now)
        if np.all(s >= s_rec - 1e-9) or s_rec[-1] <= 0.0:
            continue
        x[r], y[r] = np.interp(s, s_rec, x[r]), np.interp(s, s_rec, y[r])
        psi[r] = np.interp(s, s_rec, np.unwrap(psi[r]))
        v[r] = np.minimum(v[r], pv[r])
    return x, y, psi, v
