"""The speeds a plan aims at, and the goal's timing: the road's and the posted caps, the desired
speed along the route, the goal's speed and time windows, when a candidate arrives and where the
run ends at the goal.

The desired speed along the route is the scenario's reference (a goal's speed, the speed that
arrives in its window, else the initial speed; within the posted limits and the speed planner's
caps), stopped before the end of the mapped road; a goal with a time window re-aims it each plan
(the speed that arrives mid-window); a goal the car would miss lifts it, above a posted limit when
``planning.goal_over_speed_limit``.
"""

from __future__ import annotations

import math

import numpy as np

from avctl.planning.frenet.setting import Limits, PlanSetting
from avctl.road.traffic import Goal

BEHIND_M = 5.0
"""The plan's path starts this far behind the car [m] (the controller's projection looks back)."""
COMFORT_DECEL_MPS2 = 2.0
"""Deceleration of the desired speed's stop before the end of the mapped road [m/s^2]."""
GOAL_SPEED_MARGIN_MPS = 1.0
"""A goal's speed window is aimed at this far inside either edge (or its middle, when narrower) [m/s]."""
GOAL_INSIDE_M = 0.5
"""A candidate counts as in the goal region this far past where the path enters it [m]."""
GOAL_DEPTH_M = 5.0
"""A timed goal region is aimed at this far past its entry, or its centre when that is nearer [m]:
the longitudinal tracking lags the plan by up to 3 m after a launch (USA_Peach)."""
RESUME_ACCEL_MPS2 = 1.5
"""A candidate slower at its horizon's end than the desired speed is taken to speed back up at
this beyond it, for its arrival time at the goal [m/s^2]."""


def speed_cap(ps: PlanSetting, lim: Limits, t: float, s0: float, s: np.ndarray) -> np.ndarray:
    """The hardest speed cap at route stations ``s`` [m/s]: the road's at the limits ``lim``
    (curvature, steering, friction: the speed planner's) and the posted limit, lifted where the
    goal asks for more (:func:`goal_lift`)."""
    cap = np.interp(s, lim.road.s_m, lim.road.road_mps)
    limit = ps.scenario.speed_limit_mps
    if limit is not None:
        cap = np.minimum(cap, np.maximum(limit(s), goal_lift(ps, t, s0, s)))
    return cap


def desired_speed(ps: PlanSetting, t: float, s0: float, v0: float) -> tuple[np.ndarray, np.ndarray]:
    """(route stations from behind the car to beyond the horizon's reach, the desired speed
    there) [m, m/s]: the speed planner's (the road's limits and the scenario's reference),
    lifted where the goal asks for more, inside the goal's speed window at its station (braked
    into at the comfort deceleration), stopped before the end of the mapped road, and no faster
    than arrives at the goal inside its time window (:func:`arrival_target`)."""
    st = ps.settings
    reach = max(20.0, (v0 + 0.5 * st.accel_max_mps2 * st.horizon_s) * st.horizon_s)
    s = s0 + np.arange(-BEHIND_M, reach + 30.0, 1.0)
    road = np.interp(s, ps.road.s_m, ps.road.road_mps)
    # At the scenario's reference (a goal's speed, the speed that arrives in its window, else the
    # initial speed; within the posted limits): no speed change the goal does not ask for, each
    # of which CommonRoad's cost functions charge (SM1 and WX1 its acceleration, its path length).
    # A goal the car would miss that way lifts it (below).
    v = np.interp(s, ps.road.s_m, ps.road.limit_mps)
    if ps.scenario.speed_along == "t":
        v = np.minimum(road, ps.scenario.reference_speed(t, s0))
    v = np.maximum(v, np.minimum(goal_lift(ps, t, s0, s), road))
    window = goal_window(ps)
    goal = ps.scenario.goal
    if window is not None and goal is not None and goal.s_m is not None:
        # Inside the speed window from the region's entry on: the goal holds anywhere in it, so
        # a long region is entered at the goal's speed, not braked to it only at its centre.
        ahead = np.maximum(inside_s(goal) - s, 0.0)
        v = np.minimum(v, np.sqrt(window[1] ** 2 + 2.0 * COMFORT_DECEL_MPS2 * ahead))
    if ps.stop_s is not None and not goal_first(ps, t, s0):
        v = np.minimum(v, np.sqrt(2.0 * COMFORT_DECEL_MPS2 * np.maximum(ps.stop_s - s, 0.0)))
    t_target = arrival_target(ps, t, s0, s, v)
    if goal is not None and goal.s_m is not None and t_target is not None and t_target > t:
        v = np.minimum(v, max((goal.s_m - s0) / (t_target - t), 0.5))
    return s, v


def goal_first(ps: PlanSetting, t: float, s0: float) -> bool:
    """Whether the run ends at a goal region before the end of the mapped road: one on the path
    ahead, before that end, whose time window is still open (the desired speed then need not
    stop for the road's end; a plan still may not run past it)."""
    goal = ps.scenario.goal
    if not ps.ends_at_goal or goal is None or goal.s_m is None or ps.stop_s is None:
        return False
    entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
    return s0 < entry + GOAL_INSIDE_M < ps.stop_s + ps.car.front_m and t <= goal.time_s[1]


def arrival_target(ps: PlanSetting, t: float, s0: float, s: np.ndarray, v: np.ndarray) -> float | None:
    """When to arrive at the goal's station, re-aimed each plan: at the desired speed when that
    arrives inside its time window with a margin (a quarter of the window, at most a second),
    else the window's edge it misses by (the middle of a narrow one) [s]; None without a timed
    goal on the path ahead."""
    goal = ps.scenario.goal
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


def goal_window(ps: PlanSetting) -> tuple[float, float] | None:
    """The goal's speed window, each edge moved in by a margin (a speed on an edge is lost to
    tracking error) [m/s], if it has one."""
    goal = ps.scenario.goal
    if goal is None or goal.speed_mps is None:
        return None
    lo, hi = goal.speed_mps
    margin = min(GOAL_SPEED_MARGIN_MPS, 0.25 * (hi - lo))
    return lo + margin, hi - margin


def goal_lift(ps: PlanSetting, t: float, s0: float, s: np.ndarray) -> np.ndarray:
    """The speed the goal asks for at route stations ``s`` above a posted limit, where the goal
    wins (``goal_over_speed_limit``), else 0 [m/s]: its speed window's floor from where the car
    must accelerate to it, and on the way there the average speed that reaches it before its
    time window closes."""
    goal = ps.scenario.goal
    lift = np.zeros_like(s)
    if not ps.settings.goal_over_speed_limit or goal is None or goal.s_m is None:
        return lift
    window = goal_window(ps)
    # Past the goal for a horizon's drive: a plan must not slow for what comes after the goal.
    beyond = goal.s_m + ps.settings.horizon_s * (window[1] if window is not None else 40.0)
    if window is not None:
        ramp = window[0] ** 2 / (2.0 * ps.settings.accel_max_mps2) + 50.0
        lift = np.where((s > goal.s_m - ramp) & (s < beyond), window[0], lift)
    lo, hi = goal.time_s
    left = hi - min(0.25 * (hi - lo), 1.0) - t
    inside = deep_s(goal)
    if math.isfinite(hi) and left > 0.0 and s0 < inside:
        late = (inside - s0) / left
        lift = np.where((s >= s0 - BEHIND_M) & (s < beyond), np.maximum(lift, late), lift)
    return lift


def arrivals(ps: PlanSetting, t: float, s0: float, des_s: np.ndarray, v_des: np.ndarray
             ) -> tuple[np.ndarray, ...] | None:  # fmt: skip
    """Arrival targets at a timed goal on the path whose window opens within the horizon:
    stations just inside the region and at its centre, reached early, mid and late in the
    window (by a margin), at the desired speed held inside the goal's speed window; (stations,
    speeds, durations), or None."""
    goal = ps.scenario.goal
    if goal is None or goal.s_m is None or not math.isfinite(goal.time_s[1]) or s0 >= goal.s_m:
        return None
    lo, hi = goal.time_s[0] - t, goal.time_s[1] - t
    if hi <= 0.2 or lo > ps.settings.horizon_s:
        return None
    margin = min(0.25 * (hi - lo), 0.5)
    durations = {min(max(x, 0.3), ps.settings.horizon_s) for x in (lo + margin, 0.5 * (lo + hi), hi - margin)}
    entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
    stations = {entry + GOAL_INSIDE_M + 0.5, goal.s_m}
    v = float(np.interp(goal.s_m, des_s, v_des))
    window = goal_window(ps)
    if window is not None:
        v = min(max(v, window[0]), window[1])
    combos = [(s1, v, T) for s1 in sorted(stations) for T in sorted(durations) if s1 > s0]
    if not combos:
        return None
    return tuple(np.array(x, dtype=float) for x in zip(*combos, strict=True))


def goal_steps(ps: PlanSetting, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The step of each longitudinal candidate at which the run ends at the goal (in its time
    window, at its station and in its speed window), else the last: what happens after the end
    does not matter (``sim.end_at_goal``)."""
    last = np.full(p.shape[0], ps.n - 1, dtype=np.int64)
    goal = ps.scenario.goal
    if goal is None or not ps.ends_at_goal:
        return last
    times = t + ps.t_rel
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
    first = np.where(reached.any(axis=1), np.argmax(reached, axis=1), ps.n - 1)
    return np.maximum(first, 1).astype(np.int64)


GOAL_MISS_S = 0.05
"""A candidate that arrives this far outside the goal's time window, or farther, misses it [s]."""


def goal_time_cost(ps: PlanSetting, t: float, p: np.ndarray, v: np.ndarray, v_resume: float
                   ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The goal's timing: arriving at its station outside its time window, per s^2 (within the
    horizon; beyond it, driving on back up to ``v_resume``: :func:`time_at`); and which candidates
    miss the window so (by ``GOAL_MISS_S`` or more)."""
    goal = ps.scenario.goal
    if goal is None or goal.s_m is None or not math.isfinite(goal.time_s[1]):
        return np.zeros(p.shape[0]), np.zeros(p.shape[0], dtype=bool)
    lo, hi = goal.time_s
    # Late: not inside the region (past its entry, by a margin) when the window closes; early:
    # through it (or past its centre, where its extent along the route is not known) before
    # it opens.
    t_enter, sure_in = time_at(ps, t, p, v, deep_s(goal), v_resume)
    through = goal.s_m if goal.exit_s_m is None else max(goal.exit_s_m - GOAL_INSIDE_M, deep_s(goal))
    t_centre, sure_centre = time_at(ps, t, p, v, through, v_resume)
    late = np.maximum(t_enter - hi, 0.0)
    early = np.maximum(lo - t_centre, 0.0)
    weight = np.where(sure_in & sure_centre, 1.0, 0.3)
    return ps.settings.weight_goal_time * weight * (late + early) ** 2, late + early >= GOAL_MISS_S


def time_at(ps: PlanSetting, t: float, p: np.ndarray, v: np.ndarray, station: float,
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
    beyond = t + ps.t_rel[-1] + on_ramp + np.maximum(rest - ramp, 0.0) / top
    return np.where(within, t + ps.t_rel[k], beyond), within


def inside_s(goal: Goal) -> float:
    """The route station at which the car is inside the goal region [m] (``goal.s_m`` set)."""
    assert goal.s_m is not None
    entry = goal.entry_s_m if goal.entry_s_m is not None else goal.s_m
    return min(entry + GOAL_INSIDE_M, goal.s_m)


def deep_s(goal: Goal) -> float:
    """The station the car aims to be past when the goal's window closes [m]: inside by a
    margin (``GOAL_DEPTH_M``, at most to the centre), which the tracking lag may eat."""
    assert goal.s_m is not None
    return min(inside_s(goal) + GOAL_DEPTH_M, goal.s_m)
