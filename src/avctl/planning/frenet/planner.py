"""The sampling planner's plan: from the car's state projected on the route, its lateral and
longitudinal candidates, which pairs of them the car can drive, what each costs, the choice, and
the plan it makes (see the package's doc)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from avctl.planning.frenet.checks import candidate_poses, joint_feasible
from avctl.planning.frenet.choice import Weighed, cheapest_free, least_bad
from avctl.planning.frenet.costs import blocked_cost, oncoming, ranked_terms
from avctl.planning.frenet.goal import COMFORT_DECEL_MPS2, desired_speed, speed_cap
from avctl.planning.frenet.lateral import lateral_candidates
from avctl.planning.frenet.longitudinal import CREEP_MPS, longitudinal_candidates, near_users
from avctl.planning.frenet.setting import CarModel, Limits, PlanSetting, RoadSpeed
from avctl.planning.interfaces import Observation, Plan
from avctl.planning.prediction import Futures
from avctl.road.path import Path
from avctl.road.scenario import Scenario
from avctl.settings.planning import PlanningSettings

LOG = logging.getLogger("avctl.planning")

STANDING_MPS = 0.1
"""Below this speed the car stands: a plan starts from it at no deceleration [m/s]."""
CONSISTENT_M = 0.5
"""A plan starts from the last plan's lateral state where the car is within this of it [m]."""
CONSISTENT_MPS = 1.5
"""A plan starts from the last plan's speed where the car is within this of it [m/s]."""
RELIEF_S = 1.5
"""A car that starts beyond the lateral limit may be beyond it, less and less, for this long [s]."""
WINDOW_WITHIN_S = 1.0
"""A plan that misses the goal's time window is widened for once the window closes within the
horizon and this [s]."""
SPEED_TOLERANCE_MPS = 0.5
"""A candidate may exceed the road's speed cap by this [m/s] (the cap is sampled)."""


@dataclass(frozen=True)
class _Start:
    """What every pass of a plan along one route starts from: the time, the car's station on the
    route, its lateral state (d, d', d'') and speed and acceleration along it, the desired speed,
    the road users' futures and which of them come near."""

    t: float
    s0: float
    lateral: tuple[float, float, float]
    v0: float
    a0: float
    desired: tuple[np.ndarray, np.ndarray]
    futures: Futures
    near: np.ndarray


@dataclass
class _Route:
    """One route a plan may take (the scenario's, or another the goal allows), and what the
    planner keeps of it from plan to plan: where the car was on it, and the last plan's lateral
    polynomial along it (s0, L, coefficients) when the last plan took it."""

    setting: PlanSetting
    s_guess: float | None = None
    last: tuple | None = None


class FrenetPlanner:
    """The sampling planner (see the package's doc)."""

    name = "frenet"

    def __init__(self, scenario: Scenario, settings: PlanningSettings, car: CarModel, road: RoadSpeed,
                 follow_gap: tuple[float, float] = (2.0, 1.8), ends_at_goal: bool = True,
                 road_end_margin_m: float = 1.0, road_widened: RoadSpeed | None = None,
                 routes: tuple[tuple[Scenario, RoadSpeed, RoadSpeed], ...] = ()) -> None:  # fmt: skip
        """``follow_gap``: the standstill distance [m] and time gap [s] kept behind a road user;
        ``ends_at_goal``: the run ends where the goal holds (``sim.end_at_goal``), so what a
        candidate meets after that does not count; ``road_end_margin_m``: the car's front stands
        this far before the end of the mapped road (``sim.road_end_margin_m``); ``road_widened``:
        the road's caps at the car's own limits (default ``road``'s); ``routes``: the other routes
        the goal allows (``scenario.alternatives``), each with the road's caps along it (comfort,
        widened)."""
        common = (follow_gap, ends_at_goal, road_end_margin_m)
        self.setting = PlanSetting(scenario, settings, car, road, *common, road_widened)
        self._settings = [self.setting] + [PlanSetting(sc, settings, car, r, *common, w) for sc, r, w in routes]
        self.settings, self.car = settings, car
        self.reset()

    def reset(self) -> None:
        self._compiled = False
        self._routes = [_Route(setting) for setting in self._settings]
        self._current = 0  # the route the last plan took

    def plan(self, obs: Observation) -> Plan:
        """The cheapest collision-free plan, valid first: within the comfort caps along the route
        the last plan took, then along the others the goal allows; then within the car's own
        limits, along each alike; none free: the least bad of all (see the package's doc)."""
        st = self.settings
        futures = obs.road_users.over(obs.t_s, self.setting.n, st.step_s)
        near = near_users(self.setting, futures, obs.meas.x_m, obs.meas.y_m, obs.meas.vx_mps)
        order = [self._current] + [r for r in range(len(self._routes)) if r != self._current]
        starts: dict[int, _Start] = {}
        passes: list[tuple[int, Weighed]] = []
        # The goal's window decides a plan only once it closes within reach of the horizon: before
        # that, a plan's arrival is an estimate beyond it (and the car may still make way).
        goal = self.setting.scenario.goal
        timed = goal is not None and goal.time_s[1] - obs.t_s <= st.horizon_s + WINDOW_WITHIN_S
        for lim_of in (lambda ps: ps.comfort, lambda ps: ps.widened) if st.widen else (lambda ps: ps.comfort,):
            for r in order:
                if r not in starts:
                    starts[r] = self._start(r, obs, futures, near)
                w = self._weigh(self._routes[r].setting, lim_of(self._routes[r].setting), starts[r], timed)
                passes.append((r, w))
                if w.chosen is not None and not (timed and w.misses_window):
                    return self._plan(r, starts[r], w, w.chosen, "", self._widened_why(passes, w))
        late = [(r, w) for r, w in passes if w.chosen is not None]  # free, but none in the goal's window
        if late:
            r, w = late[0]
            assert w.chosen is not None
            return self._plan(r, starts[r], w, w.chosen, "", self._widened_why(passes, w))
        others = tuple(r != self._current for r, _ in passes)
        k, pair, why = least_bad(self.setting, [w for _, w in passes], futures, near, others)
        r, w = passes[k]
        return self._plan(r, starts[r], w, pair, why, "")

    def _start(self, r: int, obs: Observation, futures: Futures, near: np.ndarray) -> _Start:
        """Where the car is on route ``r``, and what its plans along it start from."""
        route, m = self._routes[r], obs.meas
        ps = route.setting
        proj = ps.path.project(m.x_m, m.y_m, m.psi_rad, s_guess=route.s_guess)
        s0 = route.s_guess = proj.s_m
        kappa_r0 = float(ps.path.curvature_at(s0))
        lateral = self._lateral_start(route, s0, proj.lateral_error_m, proj.heading_error_rad, kappa_r0)
        v0, a0 = self._longitudinal_start(obs, m, proj.heading_error_rad, kappa_r0, lateral[0])
        return _Start(obs.t_s, s0, lateral, v0, a0, desired_speed(ps, obs.t_s, s0, v0), futures, near)

    def _weigh(self, ps: PlanSetting, lim: Limits, start: _Start, on_time_first: bool = False) -> Weighed:
        """One pass along the route of ``ps`` within ``lim``: its candidates, which pairs the car
        can drive, their costs, the cheapest free one (:func:`~avctl.planning.frenet.choice.cheapest_free`;
        ``on_time_first``: of those inside the goal's window, where one is free); the first plan
        that finds one compiles the fallback's kernel too."""
        t, s0, v0 = start.t, start.s0, start.v0
        lon = longitudinal_candidates(ps, lim, t, s0, v0, start.a0, start.desired, start.futures, start.near)
        lat = lateral_candidates(ps, lim, s0, *start.lateral, v0, lon)
        ok = self._feasible(ps, lim, t, s0, v0, lat, lon)
        cost = self._cost(ps, s0, lat, lon)
        if ps.lanes.oncoming is not None and ps.lanes.oncoming.any():
            over_cost, back_in_time = oncoming(ps, s0, lat, lon, start.futures, start.near)
            cost += over_cost
            ok &= back_in_time
        weighed = cheapest_free(ps, lim, ok, cost, lat, lon, start.futures, start.near, not self._compiled,
                                on_time_first)  # fmt: skip
        self._compiled = self._compiled or weighed.chosen is not None
        return weighed

    @staticmethod
    def _widened_why(passes: list[tuple[int, Weighed]], best: Weighed) -> str:
        """Why the plan is one within the car's own limits ("" when it is not), logged."""
        if not best.lim.widened:
            return ""
        comfort = [w for _, w in passes if not w.lim.widened]
        routes = f" along {len(comfort)} routes" if len(comfort) > 1 else ""
        why = (f"every candidate within the comfort caps{routes} that is free of collision misses the goal's time "
               "window" if any(w.chosen is not None for w in comfort) else
               f"no candidate within the comfort caps{routes} is free of collision "
               f"({sum(w.feasible for w in comfort)} feasible)")  # fmt: skip
        LOG.info("plan at s = %.1f m: within the car's own limits: %s", comfort[0].lat["s0"], why)
        return why

    def _feasible(self, ps: PlanSetting, lim: Limits, t: float, s0: float, v0: float, lat: dict,
                  lon: dict) -> np.ndarray:  # fmt: skip
        """Which pairs the car can drive (:func:`~avctl.planning.frenet.checks.joint_feasible`)
        within the road's caps at ``lim`` (or slowing to them at the comfort deceleration: a car
        that starts faster), its lateral acceleration and friction circle, and its share of the
        steering rate; and (``lon["steerable"]``) which braking fallback pairs the car can steer
        and that stay on the road: braking harder than the planned grip is what an emergency is,
        steering faster than the car can is not."""
        st, car = self.settings, self.car
        sig_min, dsig = lat["sig"][0], lat["dsig"]
        v_cap = np.maximum(speed_cap(ps, lim, t, s0, s0 + lon["s_rel"]), v0 - COMFORT_DECEL_MPS2 * ps.t_rel[None, :])
        kappa_rate = car.curvature_rate_max_1pms * lim.steer_rate_share
        window = max(1, round(st.steer_rate_window_s / st.step_s))
        # A start beyond the lateral limit (recorded into a bend at speed) is what it is: let it
        # come back within it over RELIEF_S.
        excess = max(v0 * v0 * abs(float(ps.path.curvature_at(s0))) - lim.lateral_accel_max_mps2, 0.0)
        ok = joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"], lon["sd"], lon["sdd"], v_cap,
            car.front_m, lim.lateral_accel_max_mps2, lim.grip_mps2, kappa_rate, SPEED_TOLERANCE_MPS, window,
            st.step_s, excess, max(1, round(RELIEF_S / st.step_s)), car.curvature_max_1pm,
        )  # fmt: skip
        ok &= lat["kappa_ok"][:, None]
        b = lon["brake"]
        lon["steerable"] = lat["kappa_ok"][:, None] & joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"][b], lon["sd"][b], lon["sdd"][b],
            v_cap[b], car.front_m, math.inf, math.inf, kappa_rate, SPEED_TOLERANCE_MPS, window, st.step_s, 0.0, 1,
            car.curvature_max_1pm,
        )  # fmt: skip
        return ok

    def _cost(self, ps: PlanSetting, s0: float, lat: dict, lon: dict) -> np.ndarray:
        """Each pair's cost: its parts' own, a stop where the car cannot go on, the gap behind the
        road user ahead in the lane it ends in, the goal region's centre for the pairs that get
        there, and TR1's terms."""
        cost = lat["cost"][:, None] + lon["cost"][None, :] + blocked_cost(ps, lat, lon)
        for row, gap_cost in lon["gap_cost"].items():  # behind the road user ahead in the lane it ends in
            cost[lat["rows"] == row] += gap_cost[None, :]
        if ps.goal_sd is not None:
            reaches = lon["s_rel"][:, -1] >= ps.goal_sd[0] - s0
            cost += lat["goal_offset"][:, None] * reaches[None, :]
        return cost + ranked_terms(ps, s0, lat, lon)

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

    @staticmethod
    def _lateral_start(route: _Route, s0: float, d_meas: float, e_psi: float, kappa_r: float
                       ) -> tuple[float, float, float]:  # fmt: skip
        """(d, d', d'') a plan along ``route`` starts from: the last plan's at this station, where
        the last plan took the route and the car is within ``CONSISTENT_M`` of it (the path does not
        jump at a re-plan), else the car's own."""
        dp = math.tan(e_psi) * (1.0 - kappa_r * d_meas)
        if route.last is not None:
            s_last, length, c = route.last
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

    def _plan(self, r: int, start: _Start, w: Weighed, chosen: tuple[int, int], fallback: str, widened: str) -> Plan:
        """Pair ``chosen`` of pass ``w`` along route ``r`` as a plan: its trajectory, the path it
        draws (with the route's stations along it), what it does, why when it is a fallback, the
        fan, the road user that holds the car back, which route it takes (``extra["route"]``: 0 the
        scenario's) and why it is within the car's own limits when it is (``extra["widened"]``)."""
        t, s0 = start.t, start.s0
        lat, lon, fan, blocker = w.lat, w.lon, w.fan, w.blocker
        i, j = chosen
        sig = lat["sig"]
        x, y, h, v, a, k = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig[0], lat["dsig"],
                                           lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"])  # fmt: skip
        f = lat["factor"][i]
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * lat["dsig"])])
        path = Path.from_samples(arc, lat["x"][i], lat["y"][i], lat["th"][i], lat["kappa"][i])
        route_s = np.interp(path.s, arc, s0 + sig)
        for q, route in enumerate(self._routes):  # the lateral state carries over along this route only
            route.last = (s0, float(lat["L"][i]), lat["coeffs"][:, i].copy()) if q == r else None
        self._current = r
        row, current = int(lat["rows"][i]), int(lat["current"])
        side = "keep lane" if row == current else ("change left" if row > current else "change right")
        mode = lon["mode"][j]
        kind = f"{side}, {mode}" if mode not in ("keep", "launch", "desired speed") else f"{side}, {v[-1]:.1f} m/s"
        kind += ", within the car's own limits" if w.lim.widened else ""
        # The road user that holds the car back: the one it follows or stops behind, else the one
        # it gives way to (a cheaper candidate would have touched it).
        holder = int(lon["holder"][j])
        extra: dict[str, object] = {"held_by": holder if holder >= 0 else blocker, "route": r}
        if w.lim.widened:
            extra["widened"] = widened or fallback
        kind += f", route {r}" if r else ""
        return Plan(t + self.setting.t_rel, x, y, h, v, a, k, path, True, route_s, kind, fallback, tuple(fan), extra)
