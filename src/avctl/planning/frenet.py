"""The sampling planner (``--planner frenet``): Werling et al. (ICRA 2010) in the route's Frenet frame.

Each plan samples, from the car's state projected on the route's reference path:

* **lateral** manoeuvres: quintics ``d(s)`` of the offset from the path, from the car's offset,
  slope and curvature to the centre of the lane it is in, of the route's lane, or of a neighbour
  (``scenario.lanes``: one that runs the same way, or a two-way road's oncoming lane where the line
  may be crossed), each centre and ``planning.lane_offsets_m`` beside it, over
  ``planning.lateral_times_s`` at the current speed (and gentler ones at walking pace). Offsets as
  functions of the station, not of time: a standing car does not move sideways;
* **longitudinal** manoeuvres: quartics reaching a speed (shares of the desired speed, the speed
  that arrives at the goal mid-window, a hard launch), quintics stopping at a station (before
  the end of the mapped road) and keeping the time gap behind the nearest road user of each lane,
  over ``planning.longitudinal_times_s``; held at their end speed (or standing) to the horizon.

Every pair is tested against the car's limits (:func:`joint_feasible`: the curvature the car can
steer and its change over ``planning.steer_rate_window_s`` at the car's steering rate, the lateral
acceleration, the friction circle of the assumed friction, the acceleration bound that falls with
speed, the road's speed cap, the drivable corridor with the footprint's corners, the road's end);
the feasible pairs are ordered by cost (lateral jerk, offset from the route's lane, a lane change,
time over an oncoming lane; longitudinal jerk and acceleration, the departure from the desired
speed, arrival outside the goal's time window; and the terms TR1 ranks by: the steering rate, the
offset from the lane centre, nearness to the road user ahead), and tested for collision against
every road user's predicted poses over the horizon, cheapest first
(:func:`avctl.planning.collision.first_collision`, with a car closing from behind as much as one
ahead). The first free one is the plan. None free within ``planning.max_collision_checks``: of
those tested and the braking manoeuvres the car can steer, the one whose first contact comes last
(or never, without the headway), logged and named in the plan's note.

The desired speed along the route is the scenario's reference (a goal's speed, the speed that
arrives in its window, else the initial speed; within the posted limits and the speed planner's
caps), stopped before the end of the mapped road; a goal with a time window re-aims it each plan
(the speed that arrives mid-window); a goal the car would miss lifts it, above a posted limit when
``planning.goal_over_speed_limit``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from avctl.planning.collision import first_collision
from avctl.planning.interfaces import Observation, Plan
from avctl.planning.prediction import Futures
from avctl.planning.profiles import lateral_geometry, polynomials, quintic_offsets, ramps, tracking
from avctl.road.lanes import DEFAULT_LANE_WIDTH_M, LaneMap
from avctl.road.path import Path, project_many
from avctl.road.scenario import Scenario
from avctl.road.traffic import Goal
from avctl.settings.planning import PlanningSettings
from avctl.vehicle.params import GRAVITY_MPS2

LOG = logging.getLogger("avctl.planning")

BEHIND_M = 5.0
"""The plan's path starts this far behind the car [m] (the controller's projection looks back)."""
SIGMA_STEP_M = 0.5
"""Station spacing of the lateral candidates' geometry [m], at least (a fast car's reach is
sampled at no more than ``SIGMA_POINTS`` stations)."""
SIGMA_POINTS = 160
COMFORT_DECEL_MPS2 = 2.0
"""Deceleration of the desired speed's stop before the end of the mapped road [m/s^2]."""
GOAL_SPEED_MARGIN_MPS = 1.0
"""A goal's speed window is aimed at this far inside either edge (or its middle, when narrower) [m/s]."""
GOAL_INSIDE_M = 0.5
"""A candidate counts as in the goal region this far past where the path enters it [m]."""
GOAL_DEPTH_M = 5.0
"""A timed goal region is aimed at this far past its entry, or its centre when that is nearer [m]:
the longitudinal tracking lags the plan by up to 3 m after a launch (USA_Peach)."""
STANDING_MPS = 0.1
"""Below this speed the car stands: a plan starts from it at no deceleration [m/s]."""
CONSISTENT_M = 0.5
"""A plan starts from the last plan's lateral state where the car is within this of it [m]."""
CONSISTENT_MPS = 1.5
"""A plan starts from the last plan's speed where the car is within this of it [m/s]."""
CREEP_MPS = 0.3
"""A plan slower than this, for a car that stands, starts from standing (the pedals hold a car
still below it: measured, a plan at 0.06 m/s kept itself going for 30 s while the car stood)."""
SPEED_TOLERANCE_MPS = 0.5
"""A candidate may exceed the road's speed cap by this [m/s] (the cap is sampled)."""
FAN = 12
"""Candidates kept for the pictures of a plan."""
STOP_BLOCKED_COST = 100.0
"""The extra cost of a stop too close behind a static obstacle to steer out past it."""
RESUME_ACCEL_MPS2 = 1.5
"""A candidate slower at its horizon's end than the desired speed is taken to speed back up at
this beyond it, for its arrival time at the goal [m/s^2]."""
ONCOMING_RETURN_S = 3.0
"""A plan that ends over an oncoming lane leaves this long, at least, before what comes the other
way there reaches it [s]: a lane change back (1.7 s at the shortest) and a margin."""
HEADWAY_RAMP_S = 2.0
"""A candidate has this long to open the headway to a road user ahead [s] (the present gap is
what it is)."""


@dataclass(frozen=True)
class CarModel:
    """What the planner knows of the car: its steering, its footprint, the friction it assumes."""

    wheelbase_m: float
    curvature_max_1pm: float
    """The tightest curvature it can steer (its lock) [1/m]."""
    curvature_rate_max_1pms: float
    """The fastest the curvature may change [1/(m s)] (the steering rate over the wheelbase)."""
    front_m: float
    """The footprint kept clear reaches this far ahead of the reference point [m]."""
    rear_m: float
    """... and this far behind it [m]."""
    half_width_m: float
    mu: float
    """The road friction it assumes [-]."""
    throttle_lag_s: float = 0.0
    """The throttle's first-order time constant [s]: how fast a positive acceleration can rise."""
    speed_max_mps: float = math.inf
    """Its top speed [m/s] (on a CommonRoad file, the declared car's share)."""
    accel_switch_mps: float = math.inf
    """Above this speed the largest acceleration falls as ``accel_max v_switch / v`` [m/s] (the
    declared car's power, as CommonRoad's vehicle models bound it)."""

    def accel_bound_mps2(self, accel_max: float, speed: np.ndarray) -> np.ndarray:
        """The largest acceleration at ``speed`` [m/s^2]: ``accel_max``, falling above the switch."""
        return accel_max * np.minimum(1.0, self.accel_switch_mps / np.maximum(speed, 1e-3))


@dataclass(frozen=True)
class RoadSpeed:
    """The speed planner's caps along the route."""

    s_m: np.ndarray
    road_mps: np.ndarray
    """The road's: curvature, steering and friction (eq. 12 and ours), braked into before a bend
    at the planner's deceleration, left at any acceleration the friction circle allows [m/s]."""
    limit_mps: np.ndarray
    """The scenario's reference under it, at the planner's accelerations: the cruising speed where
    the map posts no limit [m/s]."""


@njit(cache=True)
def _lookup(table, i, q):  # type: ignore[no-untyped-def]
    """Linear interpolation in row ``i`` of an evenly spaced table at fractional index ``q``."""
    n = table.shape[1]
    if q <= 0.0:
        return table[i, 0]
    if q >= n - 1:
        return table[i, n - 1]
    k = int(q)
    w = q - k
    return table[i, k] * (1.0 - w) + table[i, k + 1] * w


@njit(cache=True)
def joint_feasible(  # type: ignore[no-untyped-def]
    sig_min, dsig, kappa, factor, sig_out, s_rel, sd, sdd, v_cap, front, a_lat_max, grip, kappa_rate_max, tol,
    rate_steps, dt,
):  # fmt: skip
    """Which (lateral, longitudinal) pairs the car can drive: ``out[i, j]``.

    ``kappa``, ``factor`` (lateral x stations): each lateral candidate's curvature and its arc
    length per route metre, on the station grid from ``sig_min`` every ``dsig``; ``sig_out``: where
    it leaves the drivable corridor; ``s_rel``, ``sd``, ``sdd`` (longitudinal x steps, ``dt``
    apart): the route station from the car, its rate and acceleration; ``v_cap`` the road's speed
    cap there. The curvature may change by at most ``kappa_rate_max`` per second over every
    ``rate_steps`` steps: the steering rate the car has, over the time its controller's preview
    spreads a change across (a polynomial's brief peak of curvature rate at its ends is spread,
    its change over that time is not).
    """
    n_lat, n_lon, n_t = kappa.shape[0], s_rel.shape[0], s_rel.shape[1]
    out = np.zeros((n_lat, n_lon), dtype=np.bool_)
    w = max(1, min(rate_steps, n_t - 1))
    max_change = kappa_rate_max * w * dt
    kap = np.empty(n_t)
    for i in range(n_lat):
        for j in range(n_lon):
            if s_rel[j, n_t - 1] + front > sig_out[i]:
                continue
            ok = True
            for k in range(n_t):
                q = (s_rel[j, k] - sig_min) / dsig
                f = _lookup(factor, i, q)
                v = sd[j, k] * f
                if v > v_cap[j, k] + tol:
                    ok = False
                    break
                kap[k] = _lookup(kappa, i, q)
                a_lat = v * v * abs(kap[k])
                a_lon = sdd[j, k] * f
                if a_lat > a_lat_max or a_lat * a_lat + a_lon * a_lon > grip * grip:
                    ok = False
                    break
                if k >= w and abs(kap[k] - kap[k - w]) > max_change:
                    ok = False
                    break
            out[i, j] = ok
    return out


@njit(cache=True)
def candidate_poses(i, s_rel, sd, sdd, sig_min, dsig, xs, ys, th, kappa, factor):  # type: ignore[no-untyped-def]
    """The Cartesian trajectory of lateral candidate ``i`` driven along ``s_rel`` (one longitudinal
    candidate's stations from the car): x, y, heading, speed, acceleration, curvature."""
    n = s_rel.shape[0]
    x, y, h, v, a, k_ = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        q = (s_rel[k] - sig_min) / dsig
        f = _lookup(factor, i, q)
        x[k], y[k], h[k] = _lookup(xs, i, q), _lookup(ys, i, q), _lookup(th, i, q)
        v[k], a[k], k_[k] = sd[k] * f, sdd[k] * f, _lookup(kappa, i, q)
    return x, y, h, v, a, k_


@njit(cache=True)
def collision_steps(  # type: ignore[no-untyped-def]
    pairs_i, pairs_j, s_rel, sd, sdd, k_end, sig_min, dsig, xs, ys, th, kappa, factor, front, rear, half_w, ox, oy,
    op, ov, olen, owid,
):  # fmt: skip
    """Each pair's first step touching a road user up to its step ``k_end[j]`` (no headway), or -1."""
    out = np.full(pairs_i.shape[0], -1, dtype=np.int64)
    for r in range(pairs_i.shape[0]):
        i, j = pairs_i[r], pairs_j[r]
        x, y, h, v, _, _ = candidate_poses(i, s_rel[j], sd[j], sdd[j], sig_min, dsig, xs, ys, th, kappa, factor)
        n = k_end[j] + 1
        out[r] = first_collision(x[:n], y[:n], h[:n], v[:n], front, rear, half_w, 0.0, 1.0, ox, oy, op, ov, olen, owid)
    return out


@njit(cache=True)
def first_free(  # type: ignore[no-untyped-def]
    pairs_i, pairs_j, s_rel, sd, sdd, k_end, sig_min, dsig, xs, ys, th, kappa, factor, front, rear, half_w,
    headway_s, ramp_steps, ox, oy, op, ov, olen, owid,
):  # fmt: skip
    """The rank of the first pair (in the order given) whose trajectory touches no road user up to
    its step ``k_end[j]`` (where the run ends: the goal), or -1."""
    for r in range(pairs_i.shape[0]):
        i, j = pairs_i[r], pairs_j[r]
        x, y, h, v, _, _ = candidate_poses(i, s_rel[j], sd[j], sdd[j], sig_min, dsig, xs, ys, th, kappa, factor)
        n = k_end[j] + 1
        if first_collision(x[:n], y[:n], h[:n], v[:n], front, rear, half_w, headway_s, ramp_steps, ox, oy, op, ov,
                           olen, owid) < 0:  # fmt: skip
            return r
    return -1


def _oncoming_lines(lanes: LaneMap) -> tuple[np.ndarray, np.ndarray]:
    """The lines into an oncoming lane at each station of ``lanes``, left and right [m]: halfway
    between its centre and the centre of the lane before it (NaN where there is none)."""
    n = lanes.s_m.size
    left, right = np.full(n, np.nan), np.full(n, np.nan)
    if lanes.oncoming is None:
        return left, right
    c, own = lanes.centres_m, lanes.own
    for j in range(n):
        for line, rows in ((left, range(own + 1, c.shape[0])), (right, range(own - 1, -1, -1))):
            for r in rows:
                if lanes.oncoming[r, j]:
                    before = r - 1 if r > own else r + 1
                    line[j] = 0.5 * (c[r, j] + c[before, j])
                    break
    return left, right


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


class FrenetPlanner:
    """The sampling planner (see the module doc)."""

    name = "frenet"

    def __init__(self, scenario: Scenario, settings: PlanningSettings, car: CarModel, road: RoadSpeed,
                 follow_gap: tuple[float, float] = (2.0, 1.8), ends_at_goal: bool = True,
                 road_end_margin_m: float = 1.0) -> None:  # fmt: skip
        """``follow_gap``: the standstill distance [m] and time gap [s] kept behind a road user;
        ``ends_at_goal``: the run ends where the goal holds (``sim.end_at_goal``), so what a
        candidate meets after that does not count; ``road_end_margin_m``: the car's front stands
        this far before the end of the mapped road (``sim.road_end_margin_m``)."""
        top = car.speed_max_mps  # the road's caps, no faster than the car goes
        road = RoadSpeed(road.s_m, np.minimum(road.road_mps, top), np.minimum(road.limit_mps, top))
        self.scenario, self.settings, self.car, self.road = scenario, settings, car, road
        self.ends_at_goal = ends_at_goal
        self.path = scenario.path
        self.lanes = scenario.lanes or LaneMap.single(scenario.path.length_m)
        self._oncoming_lines = _oncoming_lines(self.lanes)
        self.standstill_m, self.time_gap_s = follow_gap
        self.n = int(round(settings.horizon_s / settings.step_s)) + 1
        self.t_rel = settings.step_s * np.arange(self.n)
        # The route's curvature slope, for the candidates' curvature.
        self._dkappa_ref = np.gradient(self.path.curvature, self.path.s)
        road_end = scenario.road_end_s
        self.stop_s = None if road_end is None else road_end - car.front_m - road_end_margin_m
        goal = scenario.goal
        self.goal_sd: tuple[float, float] | None = None  # the goal region's centre, in the Frenet frame
        if goal is not None and goal.centre_xy is not None and goal.s_m is not None:
            on = self.path.project(*goal.centre_xy)
            self.goal_sd = (on.s_m, on.lateral_error_m)
        self.reset()

    def reset(self) -> None:
        self._compiled = False
        self.s_guess: float | None = None
        self._last: tuple | None = None  # the last plan's lateral polynomial: (s0, L, coefficients)

    # ---- the plan --------------------------------------------------------------------------

    def plan(self, obs: Observation) -> Plan:
        st, car = self.settings, self.car
        m = obs.meas
        proj = self.path.project(m.x_m, m.y_m, m.psi_rad, s_guess=self.s_guess)
        s0, self.s_guess = proj.s_m, proj.s_m
        kappa_r0 = float(self.path.curvature_at(s0))
        d0, dp0, dpp0 = self._lateral_start(s0, proj.lateral_error_m, proj.heading_error_rad, kappa_r0, m)
        v0, a0 = self._longitudinal_start(obs, m, proj.heading_error_rad, kappa_r0, d0)
        desired = self._desired_speed(obs.t_s, s0, v0)
        futures = obs.road_users.over(obs.t_s, self.n, st.step_s)
        near = self._near(futures, m.x_m, m.y_m, v0)

        lon = self._longitudinal(obs.t_s, s0, v0, a0, desired, futures, near)
        lat = self._lateral(s0, d0, dp0, dpp0, v0, lon)
        sig_min, dsig = lat["sig"][0], lat["dsig"]
        # The caps, or slowing to them at the comfort deceleration (a car that starts faster).
        v_cap = np.maximum(
            self._speed_cap(obs.t_s, s0, s0 + lon["s_rel"]), v0 - COMFORT_DECEL_MPS2 * self.t_rel[None, :]
        )
        a_lat_max = min(st.lateral_accel_max_mps2, st.friction_share * car.mu * GRAVITY_MPS2)
        grip = st.friction_share * car.mu * GRAVITY_MPS2
        kappa_rate = car.curvature_rate_max_1pms * st.steer_rate_share
        window = max(1, round(st.steer_rate_window_s / st.step_s))
        ok = joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"], lon["sd"], lon["sdd"], v_cap,
            car.front_m, a_lat_max, grip, kappa_rate, SPEED_TOLERANCE_MPS, window, st.step_s,
        )  # fmt: skip
        ok &= lat["kappa_ok"][:, None]
        # The braking fallback's pairs the car can steer and that stay on the road: braking harder
        # than the planned grip is what an emergency is, steering faster than the car can is not.
        b = lon["brake"]
        lon["steerable"] = lat["kappa_ok"][:, None] & joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"][b], lon["sd"][b], lon["sdd"][b],
            v_cap[b], car.front_m, math.inf, math.inf, kappa_rate, SPEED_TOLERANCE_MPS, window, st.step_s,
        )  # fmt: skip
        cost = lat["cost"][:, None] + lon["cost"][None, :] + self._blocked_cost(lat, lon)
        for row, gap_cost in lon["gap_cost"].items():  # behind the road user ahead in the lane it ends in
            cost[lat["rows"] == row] += gap_cost[None, :]
        if self.goal_sd is not None:
            reaches = lon["s_rel"][:, -1] >= self.goal_sd[0] - s0
            cost += lat["goal_offset"][:, None] * reaches[None, :]
        cost += self._ranked_terms(s0, lat, lon)
        if self.lanes.oncoming is not None and self.lanes.oncoming.any():
            over_cost, back_in_time = self._oncoming(s0, lat, lon, futures, near)
            cost += over_cost
            ok &= back_in_time
        chosen, fallback, fan, blocker = self._choose(ok, cost, lat, lon, futures, near)
        return self._plan(obs.t_s, s0, lat, lon, chosen, fallback, fan, blocker)

    def _longitudinal_start(self, obs: Observation, m: object, e_psi: float, kappa_r: float, d: float) -> tuple:
        """(speed along the route, acceleration) the plan starts from: the last plan's at this time
        where the car keeps within ``CONSISTENT_MPS`` of it (the speed the pedals follow does not
        jump back to the measured one at every re-plan, which a lagging throttle never catches up
        with), else the car's own (and no deceleration at a standstill)."""
        st = self.settings
        v = max(m.vx_mps * math.cos(e_psi) - m.vy_mps * math.sin(e_psi), 0.0) / max(1.0 - kappa_r * d, 0.1)  # type: ignore[attr-defined]
        a = 0.0
        last = obs.previous
        if last is not None and last.timed and last.covers(obs.t_s):
            planned = last.speed_at(obs.t_s)
            # The car stands and the plan does not mean to drive off: the plan stands too.
            creeping = v < STANDING_MPS and max(planned, last.speed_at(obs.t_s + 1.0)) < CREEP_MPS
            if abs(planned - v) < CONSISTENT_MPS and not creeping:
                v, a = planned, last.accel_at(obs.t_s)
        return v, float(np.clip(a, 0.0 if v < STANDING_MPS else -st.decel_max_mps2, st.accel_max_mps2))

    def _lateral_start(self, s0: float, d_meas: float, e_psi: float, kappa_r: float, m: object) -> tuple:
        """(d, d', d'') the plan starts from: the last plan's at this station where the car is
        within ``CONSISTENT_M`` of it (the path does not jump at a re-plan), else the car's own."""
        dp = math.tan(e_psi) * (1.0 - kappa_r * d_meas)
        if self._last is not None:
            s_last, length, c = self._last
            sig = min(max(s0 - s_last, 0.0), length)
            d = c[0] + sig * (c[1] + sig * (c[2] + sig * (c[3] + sig * (c[4] + sig * c[5]))))
            if s0 - s_last > length:
                d = c[0] + length * (c[1] + length * (c[2] + length * (c[3] + length * (c[4] + length * c[5]))))
            if abs(d - d_meas) < CONSISTENT_M:
                d1 = c[1] + sig * (2 * c[2] + sig * (3 * c[3] + sig * (4 * c[4] + sig * 5 * c[5])))
                d2 = 2 * c[2] + sig * (6 * c[3] + sig * (12 * c[4] + sig * 20 * c[5]))
                if s0 - s_last > length:
                    d1 = d2 = 0.0
                return float(d), float(d1), float(d2)
        return d_meas, dp, 0.0

    # ---- speeds ----------------------------------------------------------------------------

    def _speed_cap(self, t: float, s0: float, s: np.ndarray) -> np.ndarray:
        """The hardest speed cap at route stations ``s`` [m/s]: the road's (curvature, steering,
        friction: the speed planner's) and the posted limit, lifted where the goal asks for more
        (:meth:`_goal_lift`)."""
        cap = np.interp(s, self.road.s_m, self.road.road_mps)
        limit = self.scenario.speed_limit_mps
        if limit is not None:
            cap = np.minimum(cap, np.maximum(limit(s), self._goal_lift(t, s0, s)))
        return cap

    def _desired_speed(self, t: float, s0: float, v0: float) -> tuple[np.ndarray, np.ndarray]:
        """(route stations from behind the car to beyond the horizon's reach, the desired speed
        there) [m, m/s]: the speed planner's (the road's limits and the scenario's reference),
        lifted where the goal asks for more, inside the goal's speed window at its station (braked
        into at the comfort deceleration), stopped before the end of the mapped road, and no faster
        than arrives at the goal inside its time window (:meth:`_arrival_target`)."""
        st = self.settings
        reach = max(20.0, (v0 + 0.5 * st.accel_max_mps2 * st.horizon_s) * st.horizon_s)
        s = s0 + np.arange(-BEHIND_M, reach + 30.0, 1.0)
        road = np.interp(s, self.road.s_m, self.road.road_mps)
        # At the scenario's reference (a goal's speed, the speed that arrives in its window, else the
        # initial speed; within the posted limits): no speed change the goal does not ask for, each
        # of which CommonRoad's cost functions charge (SM1 and WX1 its acceleration, its path length).
        # A goal the car would miss that way lifts it (below).
        v = np.interp(s, self.road.s_m, self.road.limit_mps)
        if self.scenario.speed_along == "t":
            v = np.minimum(road, self.scenario.reference_speed(t, s0))
        v = np.maximum(v, np.minimum(self._goal_lift(t, s0, s), road))
        window = self._goal_window()
        goal = self.scenario.goal
        if window is not None and goal is not None and goal.s_m is not None:
            # Inside the speed window from the region's entry on: the goal holds anywhere in it, so
            # a long region is entered at the goal's speed, not braked to it only at its centre.
            ahead = np.maximum(self._inside_s(goal) - s, 0.0)
            v = np.minimum(v, np.sqrt(window[1] ** 2 + 2.0 * COMFORT_DECEL_MPS2 * ahead))
        if self.stop_s is not None and not self._goal_first(t, s0):
            v = np.minimum(v, np.sqrt(2.0 * COMFORT_DECEL_MPS2 * np.maximum(self.stop_s - s, 0.0)))
        t_target = self._arrival_target(t, s0, s, v)
        if goal is not None and goal.s_m is not None and t_target is not None and t_target > t:
            v = np.minimum(v, max((goal.s_m - s0) / (t_target - t), 0.5))
        return s, v

    def _goal_first(self, t: float, s0: float) -> bool:
        """Whether the run ends at a goal region before the end of the mapped road: one on the path
        ahead, before that end, whose time window is still open (the desired speed then need not
        stop for the road's end; a plan still may not run past it)."""
        goal = self.scenario.goal
        if not self.ends_at_goal or goal is None or goal.s_m is None or self.stop_s is None:
            return False
        entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
        return s0 < entry + GOAL_INSIDE_M < self.stop_s + self.car.front_m and t <= goal.time_s[1]

    def _arrival_target(self, t: float, s0: float, s: np.ndarray, v: np.ndarray) -> float | None:
        """When to arrive at the goal's station, re-aimed each plan: at the desired speed when that
        arrives inside its time window with a margin (a quarter of the window, at most a second),
        else the window's edge it misses by (the middle of a narrow one) [s]; None without a timed
        goal on the path ahead."""
        goal = self.scenario.goal
        if goal is None or goal.s_m is None or not math.isfinite(goal.time_s[1]) or s0 >= goal.s_m:
            return None
        lo, hi = goal.time_s
        margin = min(0.25 * (hi - lo), 1.0)
        ahead = (s >= s0) & (s <= goal.s_m)
        if ahead.sum() >= 2:
            free = t + float(np.sum(np.diff(s[ahead]) / np.maximum(v[ahead][1:], 0.5)))
        else:
            free = t + (goal.s_m - s0) / max(float(v[0]), 0.5)
        return min(max(free, lo + margin), hi - margin)

    def _goal_window(self) -> tuple[float, float] | None:
        """The goal's speed window, each edge moved in by a margin (a speed on an edge is lost to
        tracking error) [m/s], if it has one."""
        goal = self.scenario.goal
        if goal is None or goal.speed_mps is None:
            return None
        lo, hi = goal.speed_mps
        margin = min(GOAL_SPEED_MARGIN_MPS, 0.25 * (hi - lo))
        return lo + margin, hi - margin

    def _goal_lift(self, t: float, s0: float, s: np.ndarray) -> np.ndarray:
        """The speed the goal asks for at route stations ``s`` above a posted limit, where the goal
        wins (``goal_over_speed_limit``), else 0 [m/s]: its speed window's floor from where the car
        must accelerate to it, and on the way there the average speed that reaches it before its
        time window closes."""
        goal = self.scenario.goal
        lift = np.zeros_like(s)
        if not self.settings.goal_over_speed_limit or goal is None or goal.s_m is None:
            return lift
        window = self._goal_window()
        # Past the goal for a horizon's drive: a plan must not slow for what comes after the goal.
        beyond = goal.s_m + self.settings.horizon_s * (window[1] if window is not None else 40.0)
        if window is not None:
            ramp = window[0] ** 2 / (2.0 * self.settings.accel_max_mps2) + 50.0
            lift = np.where((s > goal.s_m - ramp) & (s < beyond), window[0], lift)
        lo, hi = goal.time_s
        left = hi - min(0.25 * (hi - lo), 1.0) - t
        inside = self._deep_s(goal)
        if math.isfinite(hi) and left > 0.0 and s0 < inside:
            late = (inside - s0) / left
            lift = np.where((s >= s0 - BEHIND_M) & (s < beyond), np.maximum(lift, late), lift)
        return lift

    # ---- candidates ------------------------------------------------------------------------

    def _near(self, fut: Futures, x: float, y: float, v0: float) -> np.ndarray:
        """The road users that come within reach of the car over the horizon."""
        if not len(fut):
            return np.zeros(0, dtype=np.int64)
        reach = 30.0 + (v0 + self.settings.accel_max_mps2 * self.settings.horizon_s) * self.settings.horizon_s
        with np.errstate(invalid="ignore"):
            d2 = (fut.x_m - x) ** 2 + (fut.y_m - y) ** 2
            close = np.nanmin(np.where(np.isfinite(d2), d2, np.inf), axis=1) < reach**2
        return np.flatnonzero(close)

    def _longitudinal(self, t: float, s0: float, v0: float, a0: float, desired: tuple[np.ndarray, np.ndarray],
                      fut: Futures, near: np.ndarray) -> dict:  # fmt: skip
        """The longitudinal candidates (see the module doc), their checks and costs."""
        st, car = self.settings, self.car
        des_s, v_des = desired
        times = np.array([x for x in st.longitudinal_times_s if x > 0], dtype=float)
        v_now = float(np.interp(s0, des_s, v_des))
        v_ahead = float(np.interp(s0 + v0 * st.horizon_s, des_s, v_des))
        polys = _Polys()
        ends = {round(f * v_ahead, 3) for f in st.speed_fractions} | {round(v0, 3), round(v_now, 3)}
        for v_end in sorted({v if v >= CREEP_MPS else 0.0 for v in ends}):  # a crawl is a stop
            for T in times:
                polys.add("keep", 0.0, v_end, T, quartic=True)
        if self.stop_s is not None and self.stop_s - s0 < v0 * st.horizon_s + 0.5 * v0**2 / COMFORT_DECEL_MPS2 + 20:
            polys.stop("stop before the road's end", max(self.stop_s - s0, 0.0), v0, times)
        self._blocking: list[tuple[float, float]] = []  # static road users in a lane: (rear station, offset)
        leads = self._leads(fut, near, s0)
        tracks = {row: self._lead_track(fut, lead[4], s0) for row, lead in leads.items()}
        last_steps = np.minimum((times / st.step_s + 0.5).astype(np.int64), self.n - 1)  # each duration's
        for row, (s_lead, v_lead, oid, static, lead_i) in leads.items():
            if v_lead <= 0.5:  # a stop behind it, in any lane: what is left of it is the collision test's
                polys.stop(f"stop behind {oid}", max(s_lead - self.standstill_m - s0, 0.0), v0, times, oid)
                d_lead = dict(self.lanes.lanes_at(s_lead)).get(row, 0.0)
                if static and self._passable(s_lead, d_lead, float(fut.width_m[lead_i])):
                    # It will not move off, and there is a way past it: room to steer out.
                    polys.stop(f"stop behind {oid}", max(s_lead - self.standstill_m - st.pass_room_m - s0, 0.0), v0,
                               times, oid)  # fmt: skip
                    self._blocking.append((s_lead, d_lead))
                continue
            # Where it is expected at each duration's end, and how fast: the time gap behind it then.
            at_s, at_v = tracks[row][0][last_steps], tracks[row][1][last_steps]
            for T, s_T, v_T in zip(times, at_s, at_v, strict=True):
                gap = self.standstill_m + self.time_gap_s * v_T
                polys.add(f"follow {oid}", max(s_T - gap - s0, 0.0), v_T, T, row=row, holder=oid)
        arrivals = self._arrivals(t, s0, des_s, v_des)
        if arrivals is not None:  # into the goal region inside its time window, at its speed
            for s_a, v_a, T_a in zip(*arrivals, strict=True):
                polys.add("arrive at the goal", float(s_a) - s0, float(v_a), float(T_a), hold=bool(v_a < 0.05))
        p1, v1, T1, quartic, hold = polys.arrays()
        p, v, a, j = polynomials(0.0, v0, a0, p1, v1, T1, quartic, hold, self.t_rel)
        # Launches at the whole acceleration (a car closing from behind) to the desired speed and
        # the road's cap; the desired speed followed at a comfortable and at the whole acceleration;
        # the braking fallback: stops at comfort to emergency decelerations.
        reach = s0 + np.linspace(0.0, (v0 + st.accel_max_mps2 * st.horizon_s) * st.horizon_s, 40)
        caps = self._speed_cap(t, s0, reach)
        wanted = {round(v_ahead, 3), round(float(caps.min()), 3), round(float(caps[-1]), 3)}
        launch_to = np.array(sorted(x for x in wanted if x > v0 + 0.5), dtype=float)
        decels = np.array([COMFORT_DECEL_MPS2, 0.5 * (COMFORT_DECEL_MPS2 + st.emergency_decel_mps2),
                           st.emergency_decel_mps2])  # fmt: skip
        launch = 0.95 * car.accel_bound_mps2(st.accel_max_mps2, launch_to)  # reachable at the speed launched to
        accels = np.concatenate([launch, -decels])
        ramp = ramps(0.0, v0, a0, accels, np.concatenate([launch_to, np.zeros(decels.size)]),
                     st.throttle_jerk_max_mps3, car.throttle_lag_s, st.jerk_max_mps3 * 0.9, self.t_rel)  # fmt: skip
        follow_accels = np.array([1.5, st.accel_max_mps2 * 0.95])
        track = tracking(0.0, v0, a0, des_s - s0, v_des, follow_accels, COMFORT_DECEL_MPS2 * 1.5,
                         st.throttle_jerk_max_mps3, car.throttle_lag_s, st.jerk_max_mps3 * 0.5, self.t_rel)  # fmt: skip
        p, v, a, j = (np.vstack(x) for x in zip((p, v, a, j), track, ramp, strict=True))
        modes = polys.modes + ["desired speed"] * follow_accels.size + ["launch"] * launch_to.size
        modes += ["brake"] * decels.size
        rows = np.array(polys.rows + [-99] * (follow_accels.size + accels.size))
        brake = np.zeros(len(modes), dtype=bool)
        brake[-decels.size :] = True
        ok = (v.min(axis=1) > -0.05) & np.all(a <= car.accel_bound_mps2(st.accel_max_mps2, v) + 1e-6, axis=1)
        ok &= (np.abs(j).max(axis=1) <= st.jerk_max_mps3) | brake
        # A positive acceleration rises no faster than the throttle's lag follows.
        # ... nor faster than the throttle's lag lets it approach the whole acceleration.
        lag_rise = (st.accel_max_mps2 - a) / car.throttle_lag_s if car.throttle_lag_s > 0 else np.inf
        rising = (j > 0) & (a > 0)
        ok &= np.where(rising, j - np.minimum(st.throttle_jerk_max_mps3, lag_rise), -1.0).max(axis=1) <= 0.2
        ok &= (a.min(axis=1) >= -st.decel_max_mps2 - 1e-6) | brake
        ok &= np.all(np.diff(p, axis=1) >= -1e-6, axis=1)
        k_end = self._goal_steps(t, s0 + p, v)
        if self.stop_s is not None:  # before the end of the mapped road, while the run lasts
            until = self.t_rel[None, :] <= self.t_rel[k_end][:, None] + 1e-9
            ok &= (np.where(until, p, -np.inf).max(axis=1) <= max(self.stop_s - s0, 0.0) + 0.05) | brake
        des = np.interp(p, des_s - s0, v_des)
        dt = st.step_s
        cost = st.weight_speed * np.sum((v - des) ** 2, axis=1) * dt / st.horizon_s
        cost += st.weight_longitudinal_jerk * np.sum(j**2, axis=1) * dt
        cost += st.weight_accel * np.sum(a**2, axis=1) * dt
        # Beyond the horizon each drives on, back up to the desired speed (a stop behind a road user,
        # waiting for a gap, is a delay, not the end of the drive).
        cost += self._goal_time_cost(t, s0 + p, v, float(np.interp(s0 + p[:, -1].max(), des_s, v_des)))
        cost = np.where(brake, cost + 1e3, cost)  # a fallback, never a choice
        return {
            "s_rel": p, "sd": np.maximum(v, 0.0), "sdd": a, "cost": cost, "ok": ok, "mode": modes,
            "lane_row": rows, "brake": brake, "k_end": k_end,
            "holder": np.array(polys.holders + [-1] * (follow_accels.size + accels.size), dtype=np.int64),
            "gap_cost": self._gap_costs(tracks, s0, p, v, k_end),
        }  # fmt: skip

    def _gap_costs(self, tracks: dict[int, tuple[np.ndarray, np.ndarray]], s0: float, p: np.ndarray,
                   v: np.ndarray, k_end: np.ndarray) -> dict[int, np.ndarray]:  # fmt: skip
        """Per lane row with a road user ahead (``tracks``: :meth:`_lead_track`), each longitudinal
        candidate's cost of falling short of the following gap behind it (``planning.weight_gap``,
        ``planning.weight_standstill``), and of its nearness (``planning.weight_obstacle_distance``),
        until the run ends at the goal (``k_end``)."""
        st = self.settings
        weigh_in = np.minimum(self.t_rel / HEADWAY_RAMP_S, 1.0)[None, :] * st.step_s
        weigh_in = np.where(np.arange(self.n)[None, :] <= k_end[:, None], weigh_in, 0.0)
        until = np.where(np.arange(self.n)[None, :] <= k_end[:, None], st.step_s, 0.0)
        costs = {}
        for row, (behind, _) in tracks.items():
            gap = (behind - s0)[None, :] - p
            short_time = np.maximum(self.standstill_m + self.time_gap_s * v - gap, 0.0)
            short_stand = np.maximum(self.standstill_m - gap, 0.0)
            shortfall = st.weight_gap * short_time**2 + st.weight_standstill * short_stand**2
            # TR1's distance to the road user ahead in the lane, exp(-0.2 d) (its D term).
            near = st.weight_obstacle_distance * np.exp(-0.2 * np.maximum(gap, 0.0))
            costs[row] = np.sum(shortfall * weigh_in + near * until, axis=1)
        return costs

    def _arrivals(self, t: float, s0: float, des_s: np.ndarray, v_des: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """Arrival targets at a timed goal on the path whose window opens within the horizon:
        stations just inside the region and at its centre, reached early, mid and late in the
        window (by a margin), at the desired speed held inside the goal's speed window; (stations,
        speeds, durations), or None."""
        goal = self.scenario.goal
        if goal is None or goal.s_m is None or not math.isfinite(goal.time_s[1]) or s0 >= goal.s_m:
            return None
        lo, hi = goal.time_s[0] - t, goal.time_s[1] - t
        if hi <= 0.2 or lo > self.settings.horizon_s:
            return None
        margin = min(0.25 * (hi - lo), 0.5)
        durations = {min(max(x, 0.3), self.settings.horizon_s) for x in (lo + margin, 0.5 * (lo + hi), hi - margin)}
        entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
        stations = {entry + GOAL_INSIDE_M + 0.5, goal.s_m}
        v = float(np.interp(goal.s_m, des_s, v_des))
        window = self._goal_window()
        if window is not None:
            v = min(max(v, window[0]), window[1])
        combos = [(s1, v, T) for s1 in sorted(stations) for T in sorted(durations) if s1 > s0]
        if not combos:
            return None
        return tuple(np.array(x, dtype=float) for x in zip(*combos, strict=True))

    def _goal_steps(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The step of each longitudinal candidate at which the run ends at the goal (in its time
        window, at its station and in its speed window), else the last: what happens after the end
        does not matter (``sim.end_at_goal``)."""
        last = np.full(p.shape[0], self.n - 1, dtype=np.int64)
        goal = self.scenario.goal
        if goal is None or not self.ends_at_goal:
            return last
        times = t + self.t_rel
        in_time = (times >= goal.time_s[0] - 1e-9) & (times <= goal.time_s[1] + 1e-9)
        reached = np.broadcast_to(in_time[None, :], p.shape)
        if goal.has_position:
            if goal.s_m is None:
                return last
            entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
            reached = reached & (p >= entry + GOAL_INSIDE_M)
            if goal.exit_s_m is not None:  # and not through it yet
                reached = reached & (p <= goal.exit_s_m - GOAL_INSIDE_M)
        if goal.speed_mps is not None:
            reached = reached & (v >= goal.speed_mps[0]) & (v <= goal.speed_mps[1])
        # After one step at least (as the run), the last step when never.
        first = np.where(reached.any(axis=1), np.argmax(reached, axis=1), self.n - 1)
        return np.maximum(first, 1).astype(np.int64)

    def _goal_time_cost(self, t: float, p: np.ndarray, v: np.ndarray, v_resume: float) -> np.ndarray:
        """The goal's timing: arriving at its station outside its time window, per s^2 (within the
        horizon; beyond it, driving on back up to ``v_resume``: :meth:`_time_at`)."""
        goal = self.scenario.goal
        if goal is None or goal.s_m is None or not math.isfinite(goal.time_s[1]):
            return np.zeros(p.shape[0])
        lo, hi = goal.time_s
        # Late: not inside the region (past its entry, by a margin) when the window closes; early:
        # through it (or past its centre, where its extent along the route is not known) before
        # it opens.
        t_enter, sure_in = self._time_at(t, p, v, self._deep_s(goal), v_resume)
        through = goal.s_m if goal.exit_s_m is None else max(goal.exit_s_m - GOAL_INSIDE_M, self._deep_s(goal))
        t_centre, sure_centre = self._time_at(t, p, v, through, v_resume)
        late = np.maximum(t_enter - hi, 0.0)
        early = np.maximum(lo - t_centre, 0.0)
        weight = np.where(sure_in & sure_centre, 1.0, 0.3)
        return self.settings.weight_goal_time * weight * (late + early) ** 2

    def _time_at(self, t: float, p: np.ndarray, v: np.ndarray, station: float,
                 v_resume: float = 0.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """When each longitudinal candidate reaches route station ``station`` (as ``p``, absolute):
        within the horizon, or beyond it (then not sure) driving on from its end speed, back up to
        ``v_resume`` at ``RESUME_ACCEL_MPS2`` when slower [s]; and whether within."""
        reached = p >= station
        within = np.asarray(reached.any(axis=1))
        k = np.argmax(reached, axis=1)
        rest = np.maximum(station - p[:, -1], 0.0)
        v_end = np.maximum(v[:, -1], 0.3)
        top = np.maximum(v_end, v_resume)
        a = RESUME_ACCEL_MPS2
        ramp = (top**2 - v_end**2) / (2.0 * a)  # the distance to speed back up
        on_ramp = (np.sqrt(v_end**2 + 2.0 * a * np.minimum(rest, ramp)) - v_end) / a
        beyond = t + self.t_rel[-1] + on_ramp + np.maximum(rest - ramp, 0.0) / top
        return np.where(within, t + self.t_rel[k], beyond), within

    @staticmethod
    def _inside_s(goal: Goal) -> float:
        """The route station at which the car is inside the goal region [m] (``goal.s_m`` set)."""
        assert goal.s_m is not None
        entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
        return min(entry + GOAL_INSIDE_M, goal.s_m)

    @staticmethod
    def _deep_s(goal: Goal) -> float:
        """The station the car aims to be past when the goal's window closes [m]: inside by a
        margin (``GOAL_DEPTH_M``, at most to the centre), which the tracking lag may eat."""
        assert goal.s_m is not None
        return min(FrenetPlanner._inside_s(goal) + GOAL_DEPTH_M, goal.s_m)

    def _passable(self, s_rear: float, d: float, width: float) -> bool:
        """Whether the corridor leaves the car room beside a road user (``width`` wide at offset
        ``d``) whose rear the car's front reaches at ``s_rear``: its width, its margins to the road
        and the clearance, on one side or the other."""
        left, right = self.lanes.corridor(s_rear + self.car.front_m + 1.0)
        need = 2.0 * (self.car.half_width_m + self.settings.road_margin_m + self.settings.clearance_m)
        return bool(max(left - (d + 0.5 * width), (d - 0.5 * width) - right) >= need)

    def _blocked_cost(self, lat: dict, lon: dict) -> np.ndarray:
        """``STOP_BLOCKED_COST`` for the pairs that come to stand (where they end, or braking on
        from there at the comfort deceleration) behind a static road user in its lane, too close to
        steer out past it (nearer than ``follow.standstill_m`` and ``planning.pass_room_m``): a
        myopic planner would otherwise stop where it cannot go on (measured: waiting for an
        oncoming car, it crept up to 0.4 m behind a parked car and stood there)."""
        cost = np.zeros((lat["d"].shape[0], lon["s_rel"].shape[0]))
        if not self._blocking:
            return cost
        end = lon["s_rel"][:, -1]
        stands_at = end + lon["sd"][:, -1] ** 2 / (2.0 * COMFORT_DECEL_MPS2) + lat["s0"]
        q = np.clip((end - lat["sig"][0]) / lat["dsig"], 0, lat["d"].shape[1] - 1).astype(int)
        d_end = lat["d"][:, q]  # (lateral x longitudinal)
        room = self.standstill_m + self.settings.pass_room_m - 0.5  # the stop with room to pass is clear of it
        for s_rear, d_lead in self._blocking:  # (s_rear: where the car's front would touch it)
            behind = (stands_at > s_rear - room) & (stands_at < s_rear + 1.0)
            in_lane = np.abs(d_end - d_lead) < 0.5 * DEFAULT_LANE_WIDTH_M
            cost += np.where(behind[None, :] & in_lane, STOP_BLOCKED_COST, 0.0)
        return cost

    def _ranked_terms(self, s0: float, lat: dict, lon: dict) -> np.ndarray:
        """Per pair, the terms of the cost CommonRoad's competition ranks by (TR1) that depend on
        the lateral and the longitudinal candidate together, until the run ends at the goal: the
        steering rate, ``int (l dkappa/dt)^2 dt`` (the kinematic steering of the curvature's rate,
        ``planning.weight_steer_rate``), and the offset from the nearest lane centre, ``int d^2 dt``
        (``planning.weight_lane_centre``). Along the lateral candidate's stations, as integrals over
        its route distance (``dt = ds / v``, ``dkappa/dt = v dkappa/ds``) at the longitudinal
        candidate's mean speed: a table each, read where the run ends."""
        st, lanes, car = self.settings, self.lanes, self.car
        sig, dsig = lat["sig"], lat["dsig"]
        ahead = sig >= 0.0
        dk = np.diff(lat["kappa"], axis=1, append=lat["kappa"][:, -1:]) / dsig
        col = np.clip(np.floor((s0 + sig) / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
        centres = lanes.centres_m[:, col]  # (lanes x stations)
        off = np.nanmin(np.abs(lat["d"][:, None, :] - centres[None]), axis=1, initial=np.inf)
        off = np.where(np.isfinite(off), off, 0.0)
        rate = np.cumsum(np.where(ahead, dk**2, 0.0), axis=1) * dsig  # int dkappa/ds^2 ds (lat x stations)
        offset = np.cumsum(np.where(ahead, off**2, 0.0), axis=1) * dsig  # int d^2 ds
        k_end = lon["k_end"]
        end = lon["s_rel"][np.arange(k_end.size), k_end]
        q = np.clip(np.round((end - sig[0]) / dsig).astype(int), 0, sig.size - 1)
        steps = np.arange(self.n)[None, :] <= k_end[:, None]
        v_mean = np.maximum(np.sum(lon["sd"] * steps, axis=1) / np.sum(steps, axis=1), 0.5)
        steer = st.weight_steer_rate * car.wheelbase_m**2 * rate[:, q] * v_mean[None, :]
        return steer + st.weight_lane_centre * offset[:, q] / v_mean[None, :]

    def _oncoming(self, s0: float, lat: dict, lon: dict, fut: Futures, near: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Passing over an oncoming lane, per pair: the cost of the time its footprint spends over
        the line (``planning.weight_oncoming_s``, until the run ends), and whether a pair that ends
        the horizon in the oncoming lane leaves ``ONCOMING_RETURN_S`` before what comes the other
        way there reaches it (the time to be back in its own lane): the next plans must find the
        way back clear."""
        st, car, lanes = self.settings, self.car, self.lanes
        p = s0 + lon["s_rel"]  # (lon x steps) route stations
        col = np.clip(np.floor(p / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
        q = np.clip(np.round((lon["s_rel"] - lat["sig"][0]) / lat["dsig"]).astype(int), 0, lat["d"].shape[1] - 1)
        d = lat["d"][:, q]  # (lat x lon x steps) offsets
        half = car.half_width_m
        left_line, right_line = (line[col][None] for line in self._oncoming_lines)  # NaN: none there
        with np.errstate(invalid="ignore"):
            over = (d + half > left_line) | (d - half < right_line)
        until = np.arange(self.n)[None, :] <= lon["k_end"][:, None]  # what happens after the end does not count
        cost = st.weight_oncoming_s * st.step_s * np.sum(over & until[None], axis=2)
        # Over there at the step the run would end at the goal, it is not in the goal's lane: the
        # run goes on (and what follows was never tested).
        at_goal = lon["k_end"] < self.n - 1
        ok = ~(over[:, np.arange(lon["k_end"].size), lon["k_end"]] & at_goal[None, :])
        # Ending the horizon over there (and the run goes on): what comes the other way keeps away.
        ends_over = over[:, :, -1] & ~at_goal[None, :]
        if not ends_over.any() or not near.size:
            return cost, ok
        last = np.isfinite(fut.x_m[near, -1])
        users = near[last]
        if not users.size:
            return cost, ok
        s_u, d_u, h_u = project_many(self.path, fut.x_m[users, -1], fut.y_m[users, -1], s0, 5.0, 400.0)
        toward = np.cos(fut.psi_rad[users, -1] - h_u) < -0.5  # coming the other way
        v_u = np.maximum(np.nan_to_num(fut.v_mps[users, -1]), 0.0)
        s_end = p[:, -1]  # (lon,)
        v_end = lon["sd"][:, -1]
        gap = s_u[None, :] - s_end[:, None] - car.front_m - 0.5 * fut.length_m[users][None, :]
        meets = toward[None, :] & (gap > -car.rear_m)
        t_meet = np.where(meets, np.maximum(gap, 0.0) / np.maximum(v_end[:, None] + v_u[None, :], 0.1), np.inf)
        # A road user that comes the other way in the lane the pair ends in (within a lane's width).
        d_end = d[:, :, -1]  # (lat x lon)
        same_lane = np.abs(d_end[:, :, None] - d_u[None, None, :]) < DEFAULT_LANE_WIDTH_M
        soon = same_lane & (t_meet[None, :, :] < ONCOMING_RETURN_S)
        return cost, ok & ~(ends_over & soon.any(axis=2))

    def _leads(self, fut: Futures, near: np.ndarray, s0: float) -> dict[int, tuple[float, float, int, bool, int]]:
        """The nearest road user ahead in each lane (lane row relative to the route's): the station
        the car's reference point keeps behind its rear bumper, its speed along the route, its id,
        whether it is a static obstacle, its row in ``fut``."""
        leads: dict[int, tuple[float, float, int, bool, int]] = {}
        here = near[np.isfinite(fut.x_m[near, 0])]
        if not here.size:
            return leads
        s, d, h = project_many(self.path, fut.x_m[here, 0], fut.y_m[here, 0], s0, 5.0, 200.0)
        rel = fut.psi_rad[here, 0] - h
        lanes = self.lanes
        # Ahead of the car, along the route (across or against it: the collision test's business),
        # within a lane's half width of a lane's centre.
        columns = np.clip(np.floor(s / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
        centres = lanes.centres_m[:, columns]  # (lanes x users)
        gaps = np.where(np.isfinite(centres), np.abs(centres - d[None, :]), np.inf)
        nearest = np.argmin(gaps, axis=0)
        candidates = (s > s0 + 0.5) & (np.cos(rel) >= 0.7) & (gaps[nearest, np.arange(here.size)] <= 1.5)
        rear = s - 0.5 * fut.length_m[here] - self.car.front_m
        for n in np.flatnonzero(candidates):
            row = int(nearest[n]) - lanes.own
            if row not in leads or rear[n] < leads[row][0]:
                i = int(here[n])
                speed = max(float(fut.v_mps[i, 0] * math.cos(rel[n])), 0.0)
                leads[row] = (float(rear[n]), speed, int(fut.ids[i]), bool(fut.static[i]), i)
        return leads

    def _lead_track(self, fut: Futures, i: int, s0: float) -> tuple[np.ndarray, np.ndarray]:
        """Where a lead is expected at each step of the horizon: the station the car's reference
        point keeps behind its rear bumper, and its speed along the route (held at its last known
        pose where its prediction ends)."""
        known = np.flatnonzero(np.isfinite(fut.x_m[i]))
        steps = known[np.maximum(np.searchsorted(known, np.arange(self.n), side="right") - 1, 0)]
        s, _, h = project_many(self.path, fut.x_m[i, steps], fut.y_m[i, steps], s0, 5.0, 250.0)
        rel = fut.psi_rad[i, steps] - h
        return s - (0.5 * float(fut.length_m[i]) + self.car.front_m), np.maximum(fut.v_mps[i, steps] * np.cos(rel), 0.0)

    def _lateral(self, s0: float, d0: float, dp0: float, dpp0: float, v0: float, lon: dict) -> dict:
        st, car, lanes = self.settings, self.car, self.lanes
        reach = float(lon["s_rel"][:, -1].max()) + car.front_m + 10.0
        dsig = max(SIGMA_STEP_M, (max(reach, 20.0) + BEHIND_M) / SIGMA_POINTS)
        sig = np.arange(-BEHIND_M, max(reach, 20.0) + dsig, dsig)
        # The shortest manoeuvre too, whatever the speed: an evasive one, driven slower.
        spans = {max(st.lateral_min_m, v0 * T) for T in st.lateral_times_s} | {st.lateral_min_m}
        if v0 * min(st.lateral_times_s) < st.lateral_min_m:
            # Slow, the short durations all give the shortest length: too sharp a turn out from
            # behind a parked car or a queue. Gentler ones too.
            spans |= {1.5 * st.lateral_min_m, 2.0 * st.lateral_min_m}
        lengths = sorted(spans)
        current = lanes.lane_of(s0, d0)
        targets: list[tuple[float, float, int]] = []  # (end offset, length, lane row)
        for length in lengths:
            s_end = s0 + length
            present = dict(lanes.lanes_at(s_end))
            for row in sorted({0, current - 1, current, current + 1} & set(present)):
                # Offsets within the lane it is in (room beside a parked car); another's centre.
                for off in st.lane_offsets_m if row == current else (0.0,):
                    targets.append((present[row] + off, length, row))
        targets.append((d0, lengths[0], current))  # hold the offset (the braking fallback's)
        dT = np.array([x[0] for x in targets])
        L = np.array([x[1] for x in targets])
        rows = np.array([x[2] for x in targets])
        c = quintic_offsets(d0, dp0, dpp0, dT, L)
        s_abs = s0 + sig
        xr, yr = self.path.position(s_abs)
        hr = self.path.heading_at(s_abs)
        kr = self.path.curvature_at(s_abs)
        dkr = np.interp(s_abs, self.path.s, self._dkappa_ref, left=0.0, right=0.0)
        left, right = lanes.corridor(s_abs)
        margin = st.road_margin_m
        x, y, th, kappa, factor, d, jerk2, sig_out, clear = lateral_geometry(
            c, L, sig, np.asarray(xr), np.asarray(yr), hr, kr, dkr, left, right, car.half_width_m + margin,
            car.front_m + margin, car.rear_m + margin,
        )  # fmt: skip
        kappa_ok = clear & (np.abs(kappa).max(axis=1) <= car.curvature_max_1pm)
        route_lane = {length: dict(lanes.lanes_at(s0 + length)).get(0, 0.0) for length in lengths}
        pref = np.array([route_lane[length] for length in L])
        cost = st.weight_lateral_jerk * jerk2
        cost += st.weight_offset * (dT - pref) ** 2 + st.weight_lane_change * (rows != 0)
        goal_offset = np.zeros(dT.size)
        if self.goal_sd is not None and sig[0] <= self.goal_sd[0] - s0 <= sig[-1]:
            # Through the goal region where its centre is (a goal in a lane is reached in that lane),
            # for the candidates that get there (:meth:`plan`).
            q = int(round((self.goal_sd[0] - s0 - sig[0]) / dsig))
            goal_offset = st.weight_goal_offset * (d[:, q] - self.goal_sd[1]) ** 2
        return {
            "sig": sig, "x": x, "y": y, "th": th, "kappa": kappa, "factor": factor,
            "sig_out": sig_out, "kappa_ok": kappa_ok, "cost": cost, "rows": rows, "coeffs": c, "L": L,
            "current": current, "d": d, "s0": s0, "goal_offset": goal_offset, "dsig": dsig,
        }  # fmt: skip

    # ---- the choice ------------------------------------------------------------------------

    def _choose(self, ok: np.ndarray, cost: np.ndarray, lat: dict, lon: dict, fut: Futures,
                near: np.ndarray) -> tuple[tuple[int, int], str, list, int]:  # fmt: skip
        """The cheapest collision-free pair, or the braking pair that collides last (and why); and
        the road user the cheapest feasible pair would have touched, when it is not the one chosen
        (the one the plan gives way to; -1: none)."""
        st, car = self.settings, self.car
        # A following or stopping candidate keeps to its lane: only with lateral ends in that lane.
        rows = lon["lane_row"]
        lane_match = (rows[None, :] == -99) | (rows[None, :] == lat["rows"][:, None])
        usable = ok & lane_match & lon["ok"][None, :] & ~lon["brake"][None, :]
        order = np.argsort(np.where(usable, cost, np.inf), axis=None)
        n_ok = int(usable.sum())
        ox, oy, op, ov = fut.x_m[near], fut.y_m[near], fut.psi_rad[near], fut.v_mps[near]
        olen, owid = fut.length_m[near] + 2 * st.clearance_m, fut.width_m[near] + 2 * st.clearance_m
        sig_min = lat["sig"][0]
        checked = order[: min(n_ok, st.max_collision_checks)]
        pairs_i, pairs_j = np.divmod(checked, ok.shape[1])
        tables = (lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"])
        rank = first_free(pairs_i, pairs_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min, lat["dsig"],
                          *tables,
                          car.front_m, car.rear_m, car.half_width_m, st.headway_s, HEADWAY_RAMP_S / st.step_s,
                          ox, oy, op, ov, olen, owid)  # fmt: skip
        blocker = -1
        if rank != 0 and n_ok:  # the cheapest collides: with whom, first
            i, j = int(pairs_i[0]), int(pairs_j[0])
            x, y, h, v, _, _ = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig_min, lat["dsig"],
                                               *tables)  # fmt: skip
            n = int(lon["k_end"][j]) + 1
            steps = [first_collision(x[:n], y[:n], h[:n], v[:n], car.front_m, car.rear_m, car.half_width_m,
                                    st.headway_s, HEADWAY_RAMP_S / st.step_s, ox[u:u + 1], oy[u:u + 1], op[u:u + 1],
                                    ov[u:u + 1], olen[u:u + 1], owid[u:u + 1]) for u in range(near.size)]  # fmt: skip
            touched = [(k, u) for u, k in enumerate(steps) if k >= 0]
            if touched:
                blocker = int(fut.ids[near[min(touched)[1]]])
        fan = []
        for r in np.linspace(0, max(n_ok - 1, 0), min(FAN, n_ok)).astype(int) if n_ok else []:
            i, j = divmod(int(order[r]), ok.shape[1])
            poses = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig_min, lat["dsig"], *tables)
            fan.append((poses[0], poses[1]))
        if rank >= 0:
            if not self._compiled:  # the first plan, not timed, compiles the fallback's kernel too
                collision_steps(pairs_i[:0], pairs_j[:0], lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min,
                                lat["dsig"], *tables, car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov,
                                olen, owid)  # fmt: skip
                self._compiled = True
            return (int(pairs_i[rank]), int(pairs_j[rank])), "", fan, blocker
        # None free: of those tested and the braking ones, the one whose first contact (without the
        # headway) comes last, or never; the cheapest of those. Braking alone is no answer to a car
        # closing from behind (measured: rear-ended braking in mid lane change).
        brakes = np.flatnonzero(lon["brake"])
        steerable = lon["steerable"]  # (lateral x braking)
        if not steerable.any():  # none: any lateral the car can steer at all
            steerable = np.broadcast_to(lat["kappa_ok"][:, None], steerable.shape)
        bi, k = np.nonzero(steerable)
        bj = brakes[k]
        all_i, all_j = np.concatenate([pairs_i, bi]), np.concatenate([pairs_j, bj])
        hits = collision_steps(all_i, all_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min, lat["dsig"],
                               *tables, car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov, olen,
                               owid)  # fmt: skip
        hits = np.where(hits < 0, self.n, hits)
        pair_cost = cost[all_i, all_j]
        best = int(np.lexsort((pair_cost, -hits))[0])
        when = "never touches" if hits[best] >= self.n else f"first touches at +{self.t_rel[hits[best]]:.1f} s"
        tested = f"{checked.size} tested of {n_ok} feasible" if n_ok > checked.size else f"{n_ok} feasible"
        why = f"no collision-free candidate ({tested}): the latest to collide ({when} without the headway)"
        LOG.info("plan at s = %.1f m: %s", lat["s0"], why)
        return (int(all_i[best]), int(all_j[best])), why, fan, blocker

    def _plan(self, t: float, s0: float, lat: dict, lon: dict, chosen: tuple[int, int], fallback: str,
              fan: list, blocker: int = -1) -> Plan:  # fmt: skip
        i, j = chosen
        sig = lat["sig"]
        x, y, h, v, a, k = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig[0], lat["dsig"],
                                           lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"])  # fmt: skip
        f = lat["factor"][i]
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * lat["dsig"])])
        path = Path.from_samples(arc, lat["x"][i], lat["y"][i], lat["th"][i], lat["kappa"][i])
        route_s = np.interp(path.s, arc, s0 + sig)
        self._last = (s0, float(lat["L"][i]), lat["coeffs"][:, i].copy())
        row, current = int(lat["rows"][i]), int(lat["current"])
        side = "keep lane" if row == current else ("change left" if row > current else "change right")
        mode = lon["mode"][j]
        kind = f"{side}, {mode}" if mode not in ("keep", "launch", "desired speed") else f"{side}, {v[-1]:.1f} m/s"
        # The road user that holds the car back: the one it follows or stops behind, else the one
        # it gives way to (a cheaper candidate would have touched it).
        holder = int(lon["holder"][j])
        extra = {"held_by": holder if holder >= 0 else blocker}
        return Plan(t + self.t_rel, x, y, h, v, a, k, path, True, route_s, kind, fallback, tuple(fan), extra)
