"""The longitudinal part of the coordinated controller: the speed to track and the pedals.

The reference is the speed planner's (eq. 12 with acceleration limits, on the nominal car and the
planning friction), capped so that a goal with a time window is not reached early (that cap falls
no faster than the planner's deceleration), and by the
following policy behind the road user ahead, and so that the car stands before the end of the
mapped road. Its feed-forward acceleration is the planner's,
previewed by the pedal lag, or, when a cap governs, the cap's own rate of fall; first-order
filtered (``pid.feedforward_filter_s``). A
:class:`~avctl.control.interfaces.LongitudinalLaw` (the PID of eq. 16 by default) turns it into
throttle and brake.

Following a timed plan (:meth:`SpeedControl.follow`), the reference is the plan's speed in time
and its feed-forward the plan's acceleration a pedal lag ahead: the planner has already done the
following, the goal's timing and the stops; only the stop before the end of the mapped road still
caps it (a plan that has run out must not overrun the map).
"""

from __future__ import annotations

import math

import numpy as np

from avctl.control.following import Follower
from avctl.control.interfaces import LongitudinalContext, LongitudinalLaw, StepInfo
from avctl.control.pid import lag_share
from avctl.control.speed_planner import SpeedPlanner
from avctl.planning.interfaces import Plan
from avctl.road.scenario import Scenario
from avctl.vehicle.plant import Measurement

GOAL_CREEP_MPS = 1.0
"""Slowing to reach a goal on time never goes below this speed [m/s]."""
REPLAN_MU_CHANGE = 0.03
"""The planner re-plans when the friction estimate has moved by this share since its last plan."""


class SpeedControl:
    """Planner, goal timing and car following -> the reference; a pedal law tracks it."""

    def __init__(
        self,
        scenario: Scenario,
        planner: SpeedPlanner,
        follower: Follower,
        law: LongitudinalLaw,
        sample_time_s: float,
        preview_s: float,
        emergency_decel_mps2: float,
        feedforward_filter_s: float = 0.0,
        stop_s: float | None = None,
    ) -> None:
        """``stop_s``: where the car must stand at the latest (its reference point's station before
        the end of the mapped road) [m], or None."""
        self.scenario, self.planner, self.follower, self.law = scenario, planner, follower, law
        self.stop_s = stop_s
        self.ts, self.preview_s, self.emergency_decel = sample_time_s, preview_s, emergency_decel_mps2
        self._ff_share = lag_share(sample_time_s, feedforward_filter_s)  # the feed-forward's filter
        self.mu_assumed = planner.mu
        self.reset()

    def reset(self) -> None:
        self.law.reset()
        self.follower.reset()
        self.plan: Plan | None = None
        if self.planner.mu != self.mu_assumed:
            self.planner.replan(self.mu_assumed)
        self._v_ref_prev: float | None = None
        self._goal_cap: float | None = None
        self._v_plan_prev: float | None = None
        self._replanned = False
        self._a_ff: float | None = None
        self._cap_rate = 0.0
        self._plan_stations: tuple[Plan, np.ndarray] | None = None

    def follow(self, plan: Plan) -> None:
        """Follow ``plan``'s speed in time when it is timed (else the speed policy above)."""
        self.plan = plan if plan.timed else None

    def plan_with(self, mu: float) -> None:
        """Re-plan when the planning friction has moved by ``REPLAN_MU_CHANGE`` since the last plan."""
        if abs(mu - self.planner.mu) > REPLAN_MU_CHANGE * self.planner.mu:
            self.planner.replan(mu)
            self._replanned = True

    def step(self, m: Measurement, t: float, s: float, info: StepInfo) -> tuple[float, float]:
        """Throttle [0-1] and brake pressure [MPa] at station ``s`` [m] and time ``t`` [s]."""
        return self.law.pedals(self.context(m, t, s, info))

    def context(self, m: Measurement, t: float, s: float, info: StepInfo) -> LongitudinalContext:
        """What the pedal law sees at station ``s`` [m] and time ``t`` [s]: the reference and its
        filtered feed-forward, and the map's grade."""
        v_ref, a_ff = self.reference(m, t, s, info)
        widened = self.plan is not None and bool(self.plan.extra.get("widened"))
        # A plan within the car's own limits has the throttle's lag in it already: not filtered.
        filtered = self._a_ff is not None and not widened
        self._a_ff = self._a_ff + (a_ff - self._a_ff) * self._ff_share if filtered else a_ff  # type: ignore[operator]
        a_ff = self._a_ff
        # The map's grade, for slope compensation (an HD map carries it).
        grade = float(self.scenario.grade_rad(s))
        info.v_ref_mps = v_ref
        info.v_ref_scenario_mps = self.scenario.reference_speed(t, s)
        return LongitudinalContext(m, t, v_ref, a_ff, grade, widened)

    def horizon(self, t: float, s: float, v_ref: float, n: int) -> np.ndarray:
        """The reference speed at the end of each of the next ``n`` sample intervals [m/s], from
        ``v_ref`` now at station ``s`` [m]: a timed plan's in time; else the planner's at the
        stations the reference reaches, and while a cap governs (``v_ref`` below the plan: the goal's
        timing, the stop, the road user ahead) no higher than that cap falling at its rate."""
        ts = self.ts
        out = np.empty(n)
        if self.plan is not None:
            for j in range(n):
                out[j] = self.plan.speed_at(t + ts * (j + 1))
            return out
        v_plan = self._v_plan_prev if self._v_plan_prev is not None else v_ref
        capped = v_ref < v_plan - 1e-9
        rate = min(self._cap_rate, 0.0)
        station, v = s, v_ref
        for j in range(n):
            station += v * ts
            v = self.planner.speed(t + ts * (j + 1), station)
            if capped:
                v = min(v, max(v_ref + rate * ts * (j + 1), 0.0))
            out[j] = v
        return out

    def station_error(self, t: float, s_path: float) -> float | None:
        """The station ``s_path`` on a timed plan's path [m] less where the plan is at ``t``; None
        without a timed plan."""
        plan = self.plan
        if plan is None:
            return None
        if self._plan_stations is None or self._plan_stations[0] is not plan:
            start = plan.path.project(float(plan.x_m[0]), float(plan.y_m[0]), float(plan.psi_rad[0])).s_m
            dt = np.diff(plan.t_s)
            along = np.concatenate(([0.0], np.cumsum(0.5 * (plan.v_mps[1:] + plan.v_mps[:-1]) * dt)))
            self._plan_stations = (plan, start + along)
        stations = self._plan_stations[1]
        if t >= plan.t_s[-1]:  # held beyond the horizon at the plan's last speed
            return s_path - (float(stations[-1]) + float(plan.v_mps[-1]) * (t - float(plan.t_s[-1])))
        return s_path - float(np.interp(t, plan.t_s, stations))

    def reference(self, m: Measurement, t: float, s: float, info: StepInfo) -> tuple[float, float]:
        """The speed to track [m/s] and its feed-forward acceleration [m/s^2]: the planner's speed,
        capped so that a goal on the path with a time window is not reached early (never a reason to
        go faster than planned), and by the following policy behind the road user ahead."""
        v = max(m.vx_mps, 0.0)
        # Under a timed plan, which has made room for it, the road user ahead is only logged.
        if self.plan is not None:
            lead = self.follower.ahead(t, s, m.x_m, m.y_m)
        else:
            lead = self.follower.lead(t, s, m.vx_mps)
        if lead is not None:
            info.lead_id, info.lead_gap_m, info.lead_speed_mps = lead.user.id, lead.gap_m, lead.speed_mps
        if self.plan is not None:
            return self._planned(t, s, v)
        v_plan = self.planner.speed(t, s)
        if self._replanned and self._v_plan_prev is not None:
            # A re-plan (a new friction estimate) moves the whole profile at once: the reference
            # moves to the new plan no faster than the planner's own limits, or the PID's
            # derivative kicks the pedals (an emergency stop on a slippery road, mid-manoeuvre).
            ps = self.planner.settings
            lo = self._v_plan_prev - ps.decel_max_mps2 * self.ts
            hi = self._v_plan_prev + ps.accel_max_mps2 * self.ts
            self._replanned = not lo <= v_plan <= hi
            v_plan = min(max(v_plan, lo), hi)
        v_ref = self._v_plan_prev = v_plan
        goal = self.scenario.goal
        if goal is not None and goal.s_m is not None and math.isfinite(goal.time_s[1]):
            t_mid = 0.5 * (goal.time_s[0] + goal.time_s[1])
            if t < t_mid and s < goal.s_m:
                on_time = max(self.planner.cap_to_arrive(s, goal.s_m, t_mid - t), GOAL_CREEP_MPS)
                # Timing is no reason to brake hard: the cap falls at the planned deceleration
                # (re-timed each step, the distance covered meanwhile lowers it further).
                last = v if self._goal_cap is None else self._goal_cap
                self._goal_cap = max(on_time, last - self.planner.settings.decel_max_mps2 * self.ts)
                v_ref = min(v_ref, self._goal_cap)
        # The end of the mapped road: stopped before it (a car that starts too close to stop so is
        # braked harder: the cap's own rate of fall, below).
        v_ref = min(v_ref, self._stop_cap(s, v))
        if lead is not None:
            v_ref = min(v_ref, self.follower.speed(lead, m.vx_mps, self.ts))
        v_prev, self._v_ref_prev = self._v_ref_prev, v_ref
        if v_ref < v_plan:
            # A cap governs: its own rate of fall, from the last step (a cap that starts now is a
            # step, not a rate), no more than an emergency stop. A cap that rises (a creeping or
            # departing lead) gives no push: the feedback follows it.
            rate = (v_ref - v_prev) / self.ts if v_prev is not None and v_prev < v_plan else 0.0
            self._cap_rate = min(max(rate, -self.emergency_decel), 0.0)
            return v_ref, self._cap_rate
        ahead = self.preview_s
        v_ahead = v_plan if ahead == 0.0 else self.planner.speed(t + ahead, s + v * ahead)
        v_after = self.planner.speed(t + ahead + self.ts, s + v * (ahead + self.ts))
        return v_ref, (v_after - v_ahead) / self.ts

    def _stop_cap(self, s: float, v: float) -> float:
        """The speed from which the car still stands before the end of the mapped road, braking at
        the planner's deceleration, read a pedal lag ahead [m/s] (inf without one)."""
        if self.stop_s is None:
            return math.inf
        room = max(self.stop_s - s - v * self.preview_s, 0.0)
        return math.sqrt(2.0 * self.planner.settings.decel_max_mps2 * room)

    def _planned(self, t: float, s: float, v: float) -> tuple[float, float]:
        """A timed plan's speed at ``t`` and its acceleration a pedal lag ahead. The end of the
        mapped road is the plan's business: a timed plan knows where the run ends (measured: capped
        here as well, the car braked for the road's end beyond a goal that would end the run first,
        and a car from behind ran into it); the referee ends a run that drives past it."""
        plan = self.plan
        assert plan is not None
        self._v_ref_prev = plan.speed_at(t)
        if plan.extra.get("widened"):
            # Within the car's own limits the plan's acceleration is the throttle's lagged response
            # (a launch rises as 1 - exp(-t / lag)): the command that gives it is a + lag da/dt,
            # exactly (a pedal lag ahead reads only 1 - 1/e of a launch's step at its start).
            a_now = plan.accel_at(t)
            return self._v_ref_prev, a_now + self.preview_s * (plan.accel_at(t + self.ts) - a_now) / self.ts
        return self._v_ref_prev, plan.accel_at(t + self.preview_s)
