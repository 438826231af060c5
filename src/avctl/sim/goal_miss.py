"""Why a run missed its goal: ``goal_miss_reason`` in the metrics, one of

* ``the run ended first (STATUS)``: a collision, leaving the road, losing control, ...;
* ``unreachable ...``: the route does not pass through the goal region, or even the quickest drive
  within the car's own limits from the start (its acceleration, the road's curvature, friction
  and steering caps at those limits, its top speed) reaches it after its time window has closed;
* ``in the region in time, outside its speed or orientation``: the car was inside the region during
  the window, but not as the goal asks;
* ``blocked by road user N``: the plans before the window closed were held back by that road user
  (followed, stopped behind, given way to) a fifth of the time or more;
* ``the planner fell back``: it failed (raised, overran its budget), or found no collision-free
  plan, and braked;
* ``the speed limit``: reachable only above the posted limits, which the planner keeps to
  (``planning.goal_over_speed_limit`` off);
* ``late``: none of these; the plans' own timing (and the tracking of it) came too late.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import numpy as np

from avctl.road.scenario import Scenario
from avctl.settings.run import RunConfig
from avctl.sim.replanning import PlanRecord

HELD_SHARE = 0.2
"""A road user that held this share of the plans before the window closed, or more, blocked the goal."""
GOAL_INSIDE_M = 0.5
"""Past the region's entry by this, the car is in it [m]."""


def goal_miss_reason(
    scenario: Scenario, cfg: RunConfig, status: str, records: Sequence[PlanRecord], failures: Sequence[str],
    t_s: np.ndarray, s_m: np.ndarray,
) -> str:  # fmt: skip
    """Why the run of ``scenario`` missed its goal (see the module doc): its end ``status``, its
    plans and planner failures, and the car's route station ``s_m`` at times ``t_s``."""
    goal = scenario.goal
    assert goal is not None
    lo, hi = goal.time_s
    if status not in ("ok", "road-end"):
        return f"the run ended first ({status})"
    if goal.has_position and goal.s_m is None:
        return "unreachable: the route does not pass through the goal region"
    entry = goal.s_m if goal.entry_s_m is None else goal.entry_s_m
    if entry is not None and math.isfinite(hi):
        earliest = earliest_arrival(scenario, cfg, entry + GOAL_INSIDE_M, posted_limits=False)
        if earliest > hi + 1e-9:
            declared = earliest_arrival(scenario, cfg, entry + GOAL_INSIDE_M, posted_limits=False, drive=False)
            also = (f" (the declared car's limits alone would be there at {declared:.1f} s: the car's drive gives "
                    "less)" if declared <= hi + 1e-9 else "")  # fmt: skip
            return (f"unreachable from the start: the quickest drive within the car's own limits is in the region "
                    f"at {earliest:.1f} s, its window closes at {hi:.1f} s{also}")  # fmt: skip
        in_window = (t_s >= lo - 1e-9) & (t_s <= hi + 1e-9)
        leave = math.inf if goal.exit_s_m is None else goal.exit_s_m - GOAL_INSIDE_M
        if np.any(in_window & (s_m >= entry + GOAL_INSIDE_M) & (s_m <= leave)):
            return "in the region in time, outside its speed or orientation"
    before = [r for r in records if r.t_s <= hi + 1e-9]
    held = Counter(r.held_by for r in before if r.held_by >= 0)
    if held:
        who, n = held.most_common(1)[0]
        if n >= HELD_SHARE * len(before):
            return f"blocked by road user {who}"
    if failures:
        return f"the planner fell back ({len(failures)} failed plans, the first at {failures[0]})"
    fell = [r for r in before if r.note]
    if fell:
        return (f"the planner fell back ({len(fell)} of {len(before)} plans found no collision-free way, the "
                f"first at t = {fell[0].t_s:.1f} s)")  # fmt: skip
    limits = scenario.speed_limit_mps is not None and not cfg.planning.goal_over_speed_limit
    if limits and entry is not None and earliest_arrival(scenario, cfg, entry + GOAL_INSIDE_M) > hi + 1e-9:
        return "the speed limit: within the posted limits the region is reached after its window"
    return "late"


def earliest_arrival(scenario: Scenario, cfg: RunConfig, station_m: float, posted_limits: bool = True,
                     drive: bool = True) -> float:  # fmt: skip
    """The earliest run time [s] at which the car, from its start, is at route station
    ``station_m`` within its own limits, as the sampling planner's widened pass has them: at the
    largest acceleration (the declared car's share, and with ``drive`` no more than the nominal
    car's drive gives) from its initial speed, within the road's caps at the car's own limits
    (curvature, friction, steering: :func:`avctl.control.factory.widened_planner`), the car's top
    speed, and (``posted_limits``) the posted speed limits. No throttle lag: a bound from below."""
    import dataclasses

    from avctl.control.factory import car_model, widened_planner

    speeds = widened_planner(scenario, cfg)
    car = car_model(scenario, cfg)
    if not drive:
        car = dataclasses.replace(car, drive_accel_mps2=())
    x0, y0, _ = scenario.initial_pose()
    s0 = scenario.path.project(x0, y0).s_m
    if station_m <= s0:
        return 0.0
    s = np.linspace(s0, station_m, max(2, int((station_m - s0) / 0.5) + 1))
    cap = np.minimum(np.interp(s, speeds.s, speeds.v_corner), car.speed_max_mps)
    if posted_limits and scenario.speed_limit_mps is not None:
        cap = np.minimum(cap, scenario.speed_limit_mps(s))
    accel = max(car.accel_max_mps2, cfg.planning.accel_max_mps2) if math.isfinite(car.accel_max_mps2) else math.inf
    ds = s[1] - s[0]
    v = np.empty_like(s)
    v[0] = scenario.v0
    for i in range(1, s.size):
        a = float(car.accel_bound_mps2(accel, np.array([v[i - 1]]))[0])
        a = cfg.planning.accel_max_mps2 if not math.isfinite(a) else a
        v[i] = min(cap[i], math.sqrt(v[i - 1] ** 2 + 2.0 * a * ds))
    mean = 0.5 * (v[1:] + v[:-1])
    return float(np.sum(ds / np.maximum(mean, 0.05)))
