"""The sampling planner's plan: from the car's state projected on the route, its lateral and
longitudinal candidates, which pairs of them the car can drive, what each costs, the choice, and
the plan it makes (see the package's doc)."""

from __future__ import annotations

import math

import numpy as np

from avctl.planning.frenet.checks import candidate_poses, joint_feasible
from avctl.planning.frenet.choice import choose
from avctl.planning.frenet.costs import blocked_cost, oncoming, ranked_terms
from avctl.planning.frenet.goal import COMFORT_DECEL_MPS2, desired_speed, speed_cap
from avctl.planning.frenet.lateral import lateral_candidates
from avctl.planning.frenet.longitudinal import CREEP_MPS, longitudinal_candidates, near_users
from avctl.planning.frenet.setting import CarModel, PlanSetting, RoadSpeed
from avctl.planning.interfaces import Observation, Plan
from avctl.planning.prediction import Futures
from avctl.road.path import Path
from avctl.road.scenario import Scenario
from avctl.settings.planning import PlanningSettings
from avctl.vehicle.params import GRAVITY_MPS2

STANDING_MPS = 0.1
"""Below this speed the car stands: a plan starts from it at no deceleration [m/s]."""
CONSISTENT_M = 0.5
"""A plan starts from the last plan's lateral state where the car is within this of it [m]."""
CONSISTENT_MPS = 1.5
"""A plan starts from the last plan's speed where the car is within this of it [m/s]."""
SPEED_TOLERANCE_MPS = 0.5
"""A candidate may exceed the road's speed cap by this [m/s] (the cap is sampled)."""


class FrenetPlanner:
    """The sampling planner (see the package's doc)."""

    name = "frenet"

    def __init__(self, scenario: Scenario, settings: PlanningSettings, car: CarModel, road: RoadSpeed,
                 follow_gap: tuple[float, float] = (2.0, 1.8), ends_at_goal: bool = True,
                 road_end_margin_m: float = 1.0) -> None:  # fmt: skip
        """``follow_gap``: the standstill distance [m] and time gap [s] kept behind a road user;
        ``ends_at_goal``: the run ends where the goal holds (``sim.end_at_goal``), so what a
        candidate meets after that does not count; ``road_end_margin_m``: the car's front stands
        this far before the end of the mapped road (``sim.road_end_margin_m``)."""
        self.setting = PlanSetting(scenario, settings, car, road, follow_gap, ends_at_goal, road_end_margin_m)
        self.settings, self.car, self.path = settings, car, scenario.path
        self.reset()

    def reset(self) -> None:
        self._compiled = False
        self.s_guess: float | None = None
        self._last: tuple | None = None  # the last plan's lateral polynomial: (s0, L, coefficients)

    def plan(self, obs: Observation) -> Plan:
        ps, st = self.setting, self.settings
        m = obs.meas
        proj = self.path.project(m.x_m, m.y_m, m.psi_rad, s_guess=self.s_guess)
        s0, self.s_guess = proj.s_m, proj.s_m
        kappa_r0 = float(self.path.curvature_at(s0))
        d0, dp0, dpp0 = self._lateral_start(s0, proj.lateral_error_m, proj.heading_error_rad, kappa_r0)
        v0, a0 = self._longitudinal_start(obs, m, proj.heading_error_rad, kappa_r0, d0)
        desired = desired_speed(ps, obs.t_s, s0, v0)
        futures = obs.road_users.over(obs.t_s, ps.n, st.step_s)
        near = near_users(ps, futures, m.x_m, m.y_m, v0)

        lon = longitudinal_candidates(ps, obs.t_s, s0, v0, a0, desired, futures, near)
        lat = lateral_candidates(ps, s0, d0, dp0, dpp0, v0, lon)
        ok = self._feasible(obs.t_s, s0, v0, lat, lon)
        cost = self._cost(s0, lat, lon)
        if ps.lanes.oncoming is not None and ps.lanes.oncoming.any():
            over_cost, back_in_time = oncoming(ps, s0, lat, lon, futures, near)
            cost += over_cost
            ok &= back_in_time
        chosen, fallback, fan, blocker = self._choose(ok, cost, lat, lon, futures, near)
        return self._plan(obs.t_s, s0, lat, lon, chosen, fallback, fan, blocker)

    def _feasible(self, t: float, s0: float, v0: float, lat: dict, lon: dict) -> np.ndarray:
        """Which pairs the car can drive (:func:`~avctl.planning.frenet.checks.joint_feasible`)
        within the road's caps (or slowing to them at the comfort deceleration: a car that starts
        faster), the lateral acceleration and the friction circle of the assumed friction, and the
        steering rate; and (``lon["steerable"]``) which braking fallback pairs the car can steer
        and that stay on the road: braking harder than the planned grip is what an emergency is,
        steering faster than the car can is not."""
        ps, st, car = self.setting, self.settings, self.car
        sig_min, dsig = lat["sig"][0], lat["dsig"]
        v_cap = np.maximum(speed_cap(ps, t, s0, s0 + lon["s_rel"]), v0 - COMFORT_DECEL_MPS2 * ps.t_rel[None, :])
        a_lat_max = min(st.lateral_accel_max_mps2, st.friction_share * car.mu * GRAVITY_MPS2)
        grip = st.friction_share * car.mu * GRAVITY_MPS2
        kappa_rate = car.curvature_rate_max_1pms * st.steer_rate_share
        window = max(1, round(st.steer_rate_window_s / st.step_s))
        ok = joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"], lon["sd"], lon["sdd"], v_cap,
            car.front_m, a_lat_max, grip, kappa_rate, SPEED_TOLERANCE_MPS, window, st.step_s,
        )  # fmt: skip
        ok &= lat["kappa_ok"][:, None]
        b = lon["brake"]
        lon["steerable"] = lat["kappa_ok"][:, None] & joint_feasible(
            sig_min, dsig, lat["kappa"], lat["factor"], lat["sig_out"], lon["s_rel"][b], lon["sd"][b], lon["sdd"][b],
            v_cap[b], car.front_m, math.inf, math.inf, kappa_rate, SPEED_TOLERANCE_MPS, window, st.step_s,
        )  # fmt: skip
        return ok

    def _cost(self, s0: float, lat: dict, lon: dict) -> np.ndarray:
        """Each pair's cost: its parts' own, a stop where the car cannot go on, the gap behind the
        road user ahead in the lane it ends in, the goal region's centre for the pairs that get
        there, and TR1's terms."""
        ps = self.setting
        cost = lat["cost"][:, None] + lon["cost"][None, :] + blocked_cost(ps, lat, lon)
        for row, gap_cost in lon["gap_cost"].items():  # behind the road user ahead in the lane it ends in
            cost[lat["rows"] == row] += gap_cost[None, :]
        if ps.goal_sd is not None:
            reaches = lon["s_rel"][:, -1] >= ps.goal_sd[0] - s0
            cost += lat["goal_offset"][:, None] * reaches[None, :]
        return cost + ranked_terms(ps, s0, lat, lon)

    def _choose(self, ok: np.ndarray, cost: np.ndarray, lat: dict, lon: dict, fut: Futures,
                near: np.ndarray) -> tuple[tuple[int, int], str, list, int]:  # fmt: skip
        """:func:`~avctl.planning.frenet.choice.choose`; the first plan that finds a free pair
        compiles the fallback's kernel too."""
        chosen = choose(self.setting, ok, cost, lat, lon, fut, near, compile_fallback=not self._compiled)
        self._compiled = self._compiled or not chosen[1]
        return chosen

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

    def _lateral_start(self, s0: float, d_meas: float, e_psi: float, kappa_r: float) -> tuple:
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

    def _plan(self, t: float, s0: float, lat: dict, lon: dict, chosen: tuple[int, int], fallback: str,
              fan: list, blocker: int = -1) -> Plan:  # fmt: skip
        """The chosen pair as a plan: its trajectory, the path it draws (with the route's stations
        along it), what it does, why when it is a fallback, the fan, and the road user that holds
        the car back."""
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
        return Plan(t + self.setting.t_rel, x, y, h, v, a, k, path, True, route_s, kind, fallback, tuple(fan), extra)
