"""The longitudinal candidates of a plan, along the route: quartics reaching a speed (shares of the
desired speed, the speed that arrives at the goal mid-window), quintics stopping at a station
(before the end of the mapped road, behind a standing road user) and keeping the time gap behind
the nearest road user of each lane, over ``planning.longitudinal_times_s``, held at their end speed
(or standing) to the horizon; launches at the whole acceleration, the desired speed followed, and
the braking fallback's stops. Each is checked against the car's accelerations, jerk and throttle
lag and the end of the mapped road, and costed (the departure from the desired speed, the jerk, the
acceleration, the goal's timing, the gap behind the road user ahead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from avctl.planning.frenet.costs import gap_costs
from avctl.planning.frenet.goal import (
    COMFORT_DECEL_MPS2,
    arrivals,
    goal_steps,
    goal_time_cost,
    speed_cap,
)
from avctl.planning.frenet.setting import Limits, PlanSetting
from avctl.planning.prediction import Futures
from avctl.planning.profiles import polynomials, ramps, tracking
from avctl.road.path import project_many

CREEP_MPS = 0.3
"""A plan slower than this, for a car that stands, starts from standing (the pedals hold a car
still below it: measured, a plan at 0.06 m/s kept itself going for 30 s while the car stood)."""

Desired = tuple[np.ndarray, np.ndarray]
"""The desired speed along the route: (stations, speeds) [m, m/s]."""
Track = tuple[np.ndarray, np.ndarray]
"""Where a road user ahead is expected at each step: (the station kept behind it, its speed along the route)."""
Lead = tuple[float, float, int, bool, int]
"""The road user ahead in a lane: the station the car's reference point keeps behind its rear
bumper, its speed along the route, its id, whether it is static, its row in the futures."""


@dataclass
class _Block:
    """Longitudinal candidates of one kind: their position, speed, acceleration and jerk (a row
    each), what each does, the lane it keeps to (-99: any) and the road user it follows (-1: none)."""

    profile: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    modes: list[str]
    rows: list[int] = field(default_factory=list)
    holders: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rows = self.rows or [-99] * len(self.modes)
        self.holders = self.holders or [-1] * len(self.modes)


class _Polys:
    """The polynomial candidates of one plan, as :func:`~avctl.planning.profiles.polynomials` takes
    them: end station (from the car), end speed, duration, quartic or quintic, standing after."""

    def __init__(self) -> None:
        self.p1: list[float] = []
        self.v1: list[float] = []
        self.T: list[float] = []
        self.quartic: list[bool] = []
        self.hold: list[bool] = []
        self.modes: list[str] = []
        self.rows: list[int] = []
        self.holders: list[int] = []

    def add(self, mode: str, p1: float, v1: float, T: float, quartic: bool = False, hold: bool = False,
            row: int = -99, holder: int = -1) -> None:  # fmt: skip
        """One candidate; ``row``: the lane it keeps to (-99: any); ``holder``: the road user it
        follows or stops behind (-1: none)."""
        self.p1.append(p1)
        self.v1.append(v1)
        self.T.append(T)
        self.quartic.append(quartic)
        self.hold.append(hold)
        self.modes.append(mode)
        self.rows.append(row)
        self.holders.append(holder)

    def stop(self, mode: str, dist: float, v0: float, times: np.ndarray, holder: int = -1) -> None:
        """Stops ``dist`` ahead, over each duration and over the one a constant deceleration takes."""
        for T in sorted({*times.tolist(), max(2.0 * dist / max(v0, 0.1), 1.0)}):
            self.add(mode, dist, 0.0, T, hold=True, holder=holder)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (np.array(self.p1, dtype=float), np.array(self.v1, dtype=float), np.array(self.T, dtype=float),
                np.array(self.quartic, dtype=bool), np.array(self.hold, dtype=bool))  # fmt: skip


def near_users(ps: PlanSetting, fut: Futures, x: float, y: float, v0: float) -> np.ndarray:
    """The road users that come within reach of the car over the horizon."""
    if not len(fut):
        return np.zeros(0, dtype=np.int64)
    reach = 30.0 + (v0 + ps.settings.accel_max_mps2 * ps.settings.horizon_s) * ps.settings.horizon_s
    with np.errstate(invalid="ignore"):
        d2 = (fut.x_m - x) ** 2 + (fut.y_m - y) ** 2
        close = np.nanmin(np.where(np.isfinite(d2), d2, np.inf), axis=1) < reach**2
    return np.flatnonzero(close)


def longitudinal_candidates(ps: PlanSetting, lim: Limits, t: float, s0: float, v0: float, a0: float,
                            desired: Desired, fut: Futures, near: np.ndarray) -> dict:  # fmt: skip
    """The longitudinal candidates (see the module doc) within ``lim``, their checks and costs;
    ``blocking``: the static road users in a lane that the car may pass, (the station where its
    front would touch one, its offset). Within the car's own limits (``lim.widened``), launches
    along the road's caps too: to a few speeds above the present and to the caps themselves, each
    braked into before a bend (a way out ahead of a road user closing from behind)."""
    st, car = ps.settings, ps.car
    des_s, v_des = desired
    times = np.array([x for x in st.longitudinal_times_s if x > 0], dtype=float)
    v_ahead = float(np.interp(s0 + v0 * st.horizon_s, des_s, v_des))
    polys, tracks, blocking = _polynomial_targets(ps, t, s0, v0, desired, times, v_ahead, fut, near)
    p1, v1, T1, quartic, hold = polys.arrays()
    blocks = [_Block(polynomials(0.0, v0, a0, p1, v1, T1, quartic, hold, ps.t_rel), polys.modes, polys.rows,
                     polys.holders)]  # fmt: skip
    cap = car.accel_bound_mps2(lim.accel_max_mps2, np.arange(0.0, 81.0))  # at 0, 1, 2, ... m/s
    a_top = float(cap[min(int(v0), cap.size - 1)])
    lag, jerk = car.throttle_lag_s, lim.jerk_max_mps3
    # The desired speed followed at a comfortable and at the whole acceleration.
    follow_accels = np.array([1.5, lim.accel_max_mps2 * 0.95])
    track = tracking(0.0, v0, a0, des_s - s0, v_des, follow_accels, COMFORT_DECEL_MPS2 * 1.5,
                     lim.throttle_jerk_max_mps3, lag, jerk * 0.5, ps.t_rel, cap)  # fmt: skip
    blocks.append(_Block(track, ["desired speed"] * follow_accels.size))
    # Launches at the whole acceleration (a car closing from behind) to the desired speed and the
    # road's cap.
    reach = s0 + np.linspace(0.0, (v0 + min(a_top, st.accel_max_mps2) * st.horizon_s) * st.horizon_s, 40)
    caps = speed_cap(ps, lim, t, s0, reach)
    wanted = {round(v_ahead, 3), round(float(caps.min()), 3), round(float(caps[-1]), 3)}
    launch_to = np.array(sorted(x for x in wanted if x > v0 + 0.5), dtype=float)
    launch = 0.95 * car.accel_bound_mps2(lim.accel_max_mps2, launch_to)  # reachable at the speed launched to
    blocks.append(_Block(ramps(0.0, v0, a0, launch, launch_to, lim.throttle_jerk_max_mps3, lag, jerk * 0.9,
                                ps.t_rel, cap), ["launch"] * launch_to.size))  # fmt: skip
    if lim.widened:
        blocks += _launches_along_the_caps(ps, lim, t, s0, v0, a0, cap)
    # The braking fallback: stops at comfort to emergency decelerations.
    decels = np.array([COMFORT_DECEL_MPS2, 0.5 * (COMFORT_DECEL_MPS2 + st.emergency_decel_mps2),
                       st.emergency_decel_mps2])  # fmt: skip
    blocks.append(_Block(ramps(0.0, v0, a0, -decels, np.zeros(decels.size), lim.throttle_jerk_max_mps3, lag,
                                st.jerk_max_mps3 * 0.9, ps.t_rel, cap), ["brake"] * decels.size))  # fmt: skip
    p, v, a, j = (np.vstack([b.profile[x] for b in blocks]) for x in range(4))
    modes = [m for b in blocks for m in b.modes]
    brake = np.array([m == "brake" for m in modes])
    k_end = goal_steps(ps, t, s0 + p, v)
    ok = _drivable(ps, lim, s0, p, v, a, j, brake, k_end)
    cost, misses = _cost(ps, t, s0, p, v, a, j, desired, brake)
    return {
        "s_rel": p, "sd": np.maximum(v, 0.0), "sdd": a, "cost": cost, "ok": ok, "mode": modes,
        "lane_row": np.array([r for b in blocks for r in b.rows]), "brake": brake, "k_end": k_end,
        "holder": np.array([h for b in blocks for h in b.holders], dtype=np.int64),
        "gap_cost": gap_costs(ps, tracks, s0, p, v, k_end), "blocking": blocking, "misses": misses,
    }  # fmt: skip


LAUNCH_GAINS_MPS = (2.0, 4.0, 7.0)
"""A widened plan's launches along the road's caps speed up by these at most, or to the caps [m/s]."""


def _launches_along_the_caps(ps: PlanSetting, lim: Limits, t: float, s0: float, v0: float, a0: float,
                             cap: np.ndarray) -> list[_Block]:  # fmt: skip
    """Drives at the car's whole acceleration to a few speeds above the present (``LAUNCH_GAINS_MPS``)
    and to the road's caps, each braked into before a bend at the planner's deceleration: the
    widened pass's way out ahead of a road user closing from behind."""
    st = ps.settings
    reach = (v0 + 0.5 * float(cap.max()) * st.horizon_s) * st.horizon_s + 30.0
    s = s0 + np.arange(-5.0, reach, 1.0)
    road = speed_cap(ps, lim, t, s0, s)
    out = []
    for top in (*(v0 + g for g in LAUNCH_GAINS_MPS), math.inf):
        track = tracking(0.0, v0, a0, s - s0, np.minimum(road, top), np.array([lim.accel_max_mps2]),
                         st.decel_max_mps2, lim.throttle_jerk_max_mps3, ps.car.throttle_lag_s, lim.jerk_max_mps3 * 0.5,
                         ps.t_rel, cap)  # fmt: skip
        out.append(_Block(track, ["launch along the road"]))
    return out


def _polynomial_targets(ps: PlanSetting, t: float, s0: float, v0: float, desired: Desired, times: np.ndarray,
                        v_ahead: float, fut: Futures, near: np.ndarray
                        ) -> tuple[_Polys, dict[int, Track], list[tuple[float, float]]]:  # fmt: skip
    """The polynomials' targets: speeds kept, stops (the road's end, behind standing road users),
    the time gap behind each lane's road user ahead, arrivals at the goal; with the road users
    ahead's tracks (per lane row) and the static ones that may be passed."""
    st = ps.settings
    des_s, v_des = desired
    v_now = float(np.interp(s0, des_s, v_des))
    polys = _Polys()
    ends = {round(f * v_ahead, 3) for f in st.speed_fractions} | {round(v0, 3), round(v_now, 3)}
    for v_end in sorted({v if v >= CREEP_MPS else 0.0 for v in ends}):  # a crawl is a stop
        for T in times:
            polys.add("keep", 0.0, v_end, T, quartic=True)
    if ps.stop_s is not None and ps.stop_s - s0 < v0 * st.horizon_s + 0.5 * v0**2 / COMFORT_DECEL_MPS2 + 20:
        polys.stop("stop before the road's end", max(ps.stop_s - s0, 0.0), v0, times)
    blocking: list[tuple[float, float]] = []  # static road users in a lane: (rear station, offset)
    leads = lead_users(ps, fut, near, s0)
    tracks = {row: lead_track(ps, fut, lead[4], s0) for row, lead in leads.items()}
    last_steps = np.minimum((times / st.step_s + 0.5).astype(np.int64), ps.n - 1)  # each duration's
    for row, (s_lead, v_lead, oid, static, lead_i) in leads.items():
        if v_lead <= 0.5:  # a stop behind it, in any lane: what is left of it is the collision test's
            polys.stop(f"stop behind {oid}", max(s_lead - ps.standstill_m - s0, 0.0), v0, times, oid)
            d_lead = dict(ps.lanes.lanes_at(s_lead)).get(row, 0.0)
            if static and passable(ps, s_lead, d_lead, float(fut.width_m[lead_i])):
                # It will not move off, and there is a way past it: room to steer out.
                polys.stop(f"stop behind {oid}", max(s_lead - ps.standstill_m - st.pass_room_m - s0, 0.0), v0,
                           times, oid)  # fmt: skip
                blocking.append((s_lead, d_lead))
            continue
        # Where it is expected at each duration's end, and how fast: the time gap behind it then.
        at_s, at_v = tracks[row][0][last_steps], tracks[row][1][last_steps]
        for T, s_T, v_T in zip(times, at_s, at_v, strict=True):
            gap = ps.standstill_m + ps.time_gap_s * v_T
            polys.add(f"follow {oid}", max(s_T - gap - s0, 0.0), v_T, T, row=row, holder=oid)
    targets = arrivals(ps, t, s0, des_s, v_des)
    if targets is not None:  # into the goal region inside its time window, at its speed
        for s_a, v_a, T_a in zip(*targets, strict=True):
            polys.add("arrive at the goal", float(s_a) - s0, float(v_a), float(T_a), hold=bool(v_a < 0.05))
    return polys, tracks, blocking


def _drivable(ps: PlanSetting, lim: Limits, s0: float, p: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
              brake: np.ndarray, k_end: np.ndarray) -> np.ndarray:  # fmt: skip
    """Which longitudinal candidates the car can drive within ``lim``: no reversing, the
    acceleration bound that falls with speed, the jerk, the throttle's lag, the deceleration (the
    braking fallback's own), and no farther than the stop before the end of the mapped road while
    the run lasts."""
    st, car = ps.settings, ps.car
    bound = car.accel_bound_mps2(lim.accel_max_mps2, v)
    ok = (v.min(axis=1) > -0.05) & np.all(a <= bound + 1e-6, axis=1)
    ok &= (np.abs(j).max(axis=1) <= lim.jerk_max_mps3) | brake
    # A positive acceleration rises no faster than the throttle's lag follows.
    # ... nor faster than the throttle's lag lets it approach the whole acceleration.
    lag_rise = (bound - a) / car.throttle_lag_s if car.throttle_lag_s > 0 else np.inf
    rising = (j > 0) & (a > 0)
    ok &= np.where(rising, j - np.minimum(lim.throttle_jerk_max_mps3, lag_rise), -1.0).max(axis=1) <= 0.2
    ok &= (a.min(axis=1) >= -st.decel_max_mps2 - 1e-6) | brake
    ok &= np.all(np.diff(p, axis=1) >= -1e-6, axis=1)
    if ps.stop_s is not None:  # before the end of the mapped road, while the run lasts
        until = ps.t_rel[None, :] <= ps.t_rel[k_end][:, None] + 1e-9
        ok &= (np.where(until, p, -np.inf).max(axis=1) <= max(ps.stop_s - s0, 0.0) + 0.05) | brake
    return ok


def _cost(ps: PlanSetting, t: float, s0: float, p: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
          desired: Desired, brake: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The longitudinal candidates' cost: the departure from the desired speed, the jerk, the
    acceleration and the goal's timing (the braking fallback's a fallback, never a choice); and
    which miss the goal's time window."""
    st = ps.settings
    des_s, v_des = desired
    des = np.interp(p, des_s - s0, v_des)
    dt = st.step_s
    cost = st.weight_speed * np.sum((v - des) ** 2, axis=1) * dt / st.horizon_s
    cost += st.weight_longitudinal_jerk * np.sum(j**2, axis=1) * dt
    cost += st.weight_accel * np.sum(a**2, axis=1) * dt
    # Beyond the horizon each drives on, back up to the desired speed (a stop behind a road user,
    # waiting for a gap, is a delay, not the end of the drive).
    timing, misses = goal_time_cost(ps, t, s0 + p, v, float(np.interp(s0 + p[:, -1].max(), des_s, v_des)))
    return np.where(brake, cost + timing + 1e3, cost + timing), misses


def passable(ps: PlanSetting, s_rear: float, d: float, width: float) -> bool:
    """Whether the corridor leaves the car room beside a road user (``width`` wide at offset
    ``d``) whose rear the car's front reaches at ``s_rear``: its width, its margins to the road
    and the clearance, on one side or the other."""
    left, right = ps.lanes.corridor(s_rear + ps.car.front_m + 1.0)
    need = 2.0 * (ps.car.half_width_m + ps.settings.road_margin_m + ps.settings.clearance_m)
    return bool(max(left - (d + 0.5 * width), (d - 0.5 * width) - right) >= need)


def lead_users(ps: PlanSetting, fut: Futures, near: np.ndarray, s0: float) -> dict[int, Lead]:
    """The nearest road user ahead in each lane (lane row relative to the route's), as :data:`Lead`."""
    leads: dict[int, Lead] = {}
    here = near[np.isfinite(fut.x_m[near, 0])]
    if not here.size:
        return leads
    s, d, h = project_many(ps.path, fut.x_m[here, 0], fut.y_m[here, 0], s0, 5.0, 200.0)
    rel = fut.psi_rad[here, 0] - h
    lanes = ps.lanes
    # Ahead of the car, along the route (across or against it: the collision test's business),
    # within a lane's half width of a lane's centre.
    columns = np.clip(np.floor(s / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
    centres = lanes.centres_m[:, columns]  # (lanes x users)
    gaps = np.where(np.isfinite(centres), np.abs(centres - d[None, :]), np.inf)
    nearest = np.argmin(gaps, axis=0)
    candidates = (s > s0 + 0.5) & (np.cos(rel) >= 0.7) & (gaps[nearest, np.arange(here.size)] <= 1.5)
    rear = s - 0.5 * fut.length_m[here] - ps.car.front_m
    for n in np.flatnonzero(candidates):
        row = int(nearest[n]) - lanes.own
        if row not in leads or rear[n] < leads[row][0]:
            i = int(here[n])
            speed = max(float(fut.v_mps[i, 0] * math.cos(rel[n])), 0.0)
            leads[row] = (float(rear[n]), speed, int(fut.ids[i]), bool(fut.static[i]), i)
    return leads


def lead_track(ps: PlanSetting, fut: Futures, i: int, s0: float) -> Track:
    """Where a lead is expected at each step of the horizon: the station the car's reference
    point keeps behind its rear bumper, and its speed along the route (held at its last known
    pose where its prediction ends)."""
    known = np.flatnonzero(np.isfinite(fut.x_m[i]))
    steps = known[np.maximum(np.searchsorted(known, np.arange(ps.n), side="right") - 1, 0)]
    s, _, h = project_many(ps.path, fut.x_m[i, steps], fut.y_m[i, steps], s0, 5.0, 250.0)
    rel = fut.psi_rad[i, steps] - h
    return s - (0.5 * float(fut.length_m[i]) + ps.car.front_m), np.maximum(fut.v_mps[i, steps] * np.cos(rel), 0.0)
