"""The reference speed to the goal and the speed limits along the route (MAX_SPEED signs, else by
lanelet type).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avctl.road.commonroad.goals import GOAL_ON_PATH_M
from avctl.road.path import Path
from avctl.road.profile import Profile
from avctl.road.scenario import KPH, StartState
from avctl.road.traffic import Goal

DEFAULT_SPEED_KPH = 30.0
"""Reference speed when the file gives none and the car starts (near) standing [km/h]."""
STANDING_MPS = 1.0
"""An initial speed below this is a standing start for the reference speed's choice [m/s]."""
GOAL_LAUNCH_ACCEL_MPS2 = 1.0
"""Acceleration the speed to the goal allows for reaching it from the initial speed [m/s^2] (below
the planner's 1.5, so the controller's arrival cap, not the launch, sets the timing)."""
GOAL_SPEED_MARGIN_SHARE, GOAL_SPEED_MARGIN_MPS = 0.2, 1.0
"""The speed aimed at inside a goal's speed interval keeps this share of its width, up to this
many m/s, from either edge."""
DEFAULT_LIMIT_KPH = {"urban": 50.0, "country": 100.0, "highway": 130.0, "interstate": 130.0}
"""Speed limit of a lanelet without a MAX_SPEED sign, by its type [km/h]."""


def _speed_limit(network: Any, lanelet: Any) -> float:
    """A lanelet's limit [m/s]: its smallest MAX_SPEED sign, else its type's default, else inf."""
    limit = math.inf
    for sign_id in lanelet.traffic_signs or []:
        for element in network.find_traffic_sign_by_id(sign_id).traffic_sign_elements:
            if element.traffic_sign_element_id.name == "MAX_SPEED" and element.additional_values:
                try:
                    limit = min(limit, float(element.additional_values[0]))
                except ValueError:
                    continue
    if math.isfinite(limit):
        return limit
    types = {getattr(t, "value", str(t)) for t in (lanelet.lanelet_type or set())}
    defaults = [DEFAULT_LIMIT_KPH[t] * KPH for t in types if t in DEFAULT_LIMIT_KPH]
    return min(defaults) if defaults else math.inf


def _cruise_to_arrive(distance_m: float, time_s: float, v0: float, accel: float) -> float:
    """The speed [m/s] that, reached from ``v0`` at ``accel`` and then held, covers ``distance_m``
    in ``time_s``; when ``accel`` is too low for that, the end speed of the uniform acceleration
    that does (the planner may accelerate harder). A start faster than the average needed gives
    the average: the controller's arrival cap slows the car to it."""
    average = distance_m / time_s
    if average <= v0:
        return average
    # distance = v T - (v - v0)^2 / (2 a): with u = v - v0, u^2 - 2 a T u + 2 a (D - v0 T) = 0.
    disc = (accel * time_s) ** 2 - 2.0 * accel * (distance_m - v0 * time_s)
    if disc <= 0.0:
        return 2.0 * average - v0
    return v0 + accel * time_s - math.sqrt(disc)


NO_LIMIT_MPS = 100.0
"""The speed limit profile's value where the map posts none [m/s]."""


def _lanelet_limits(network: Any, route_ids: list[int], path: Path) -> list[tuple[float, float]]:
    """(where along the path each route lanelet begins [m], its speed limit [m/s], inf for none)."""
    out: list[tuple[float, float]] = []
    for lid in route_ids:
        lanelet = network.find_lanelet_by_id(lid)
        first = np.asarray(lanelet.center_vertices, dtype=float)[0]
        s_at = max(path.project(float(first[0]), float(first[1])).s_m, (out[-1][0] if out else 0.0) + 0.02)
        if s_at >= path.length_m:
            break
        out.append((s_at, _speed_limit(network, lanelet)))
    return out


def speed_limits(network: Any, route_ids: list[int], path: Path) -> Profile | None:
    """The posted speed limit along the path (``NO_LIMIT_MPS`` where none), or None when the map
    posts none anywhere on the route."""
    pieces = [(s_at, min(limit, NO_LIMIT_MPS)) for s_at, limit in _lanelet_limits(network, route_ids, path)]
    if not pieces or all(limit >= NO_LIMIT_MPS for _, limit in pieces):
        return None
    knots, values = [0.0], [pieces[0][1]]
    for s_at, limit in pieces[1:]:
        knots += [s_at - 0.01, s_at]
        values += [values[-1], limit]
    return Profile(np.array(knots), np.array(values), "speed limit")


def reference_speed_profile(
    network: Any,
    route_ids: list[int],
    path: Path,
    start: StartState,
    goal: Goal,
    speed_kph: float | None,
    s_enter: float | None = None,
) -> tuple[Profile, str]:
    """The speed reference along the path (see the module doc) and where it came from."""
    s_goal = None  # where along the path the goal is, when it is on it (within a lane's width)
    if goal.centre_xy is not None:
        on_path = path.project(*goal.centre_xy)
        if abs(on_path.lateral_error_m) < GOAL_ON_PATH_M:
            s_goal = on_path.s_m
    if speed_kph is not None:
        target, why = speed_kph * KPH, "scenario.speed_kph"
    elif s_goal is not None and math.isfinite(goal.time_s[1]) and goal.time_s[1] > 0:
        t_goal = 0.5 * (goal.time_s[0] + goal.time_s[1])
        ahead = s_goal - path.project(start.x_m, start.y_m).s_m
        target = _cruise_to_arrive(max(ahead, 0.0), max(t_goal, 0.1), start.speed_mps, GOAL_LAUNCH_ACCEL_MPS2)
        why = "the goal region at the middle of its time interval"
        if target < STANDING_MPS:
            target, why = (
                max(start.speed_mps, DEFAULT_SPEED_KPH * KPH),
                "the initial speed or the default (the goal is at hand)",
            )
    elif start.speed_mps >= STANDING_MPS:
        target, why = start.speed_mps, "the initial speed"
    else:
        target, why = DEFAULT_SPEED_KPH * KPH, f"the default {DEFAULT_SPEED_KPH:g} km/h (a standing start)"
    at_goal = target
    if goal.speed_mps is not None and speed_kph is None:
        # The goal's speed interval holds at the goal; with no goal position, everywhere.
        # Aimed inside the interval by a margin: a speed on its edge is lost to tracking error.
        lo, hi = goal.speed_mps
        margin = min(GOAL_SPEED_MARGIN_SHARE * (hi - lo), GOAL_SPEED_MARGIN_MPS)
        at_goal = min(max(target, lo + margin), hi - margin)
        why += f", {at_goal:.1f} m/s at the goal (its speed interval)"
        if not goal.has_position:
            target = at_goal
    # Each route lanelet's limit, from where it begins along the path.
    knots, values = [0.0], [target]
    for s_at, limit in _lanelet_limits(network, route_ids, path):
        knots += [s_at - 0.01, s_at]
        values += [values[-1], min(target, limit)]
    # The goal's speed holds from where the path enters its region (the centre's s when unknown).
    s_at_goal = s_enter if s_enter is not None else s_goal
    if s_at_goal is not None and at_goal != target and 0.0 < s_at_goal < path.length_m:
        i = int(np.searchsorted(knots, s_at_goal))
        knots = [*knots[:i], s_at_goal - 0.01, s_at_goal]
        values = [*values[:i], values[i - 1], min(at_goal, values[i - 1])]
    if len(knots) == 1:
        return Profile.constant(target, "speed"), why
    return Profile(np.array(knots), np.array(values), "speed"), why
