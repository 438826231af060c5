"""The planning problem's goal region as a :class:`~avctl.road.traffic.Goal`: its own test at the
file's time steps, its time window, and where the route enters and leaves it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avctl.road.commonroad.reading import exact_value, solution_state
from avctl.road.commonroad.reference import foot_on_polyline
from avctl.road.path import Path
from avctl.road.traffic import Goal

GOAL_ON_PATH_M = 3.5
"""A goal region whose centre lies within this of the path is on the route (a lane's width) [m]."""


def _outer_bounds(goal_state: Any) -> tuple[float, float, float, float, float, float]:
    """(first step, last step, x min, x max, y min, y max) outside of which a goal state cannot be
    reached (infinite where it sets no bound)."""
    ts = getattr(goal_state, "time_step", None)
    t0, t1 = (float(ts.start), float(ts.end)) if ts is not None and hasattr(ts, "start") else (-math.inf, math.inf)
    box = (-math.inf, math.inf, -math.inf, math.inf)
    position = getattr(goal_state, "position", None)
    if position is not None:
        try:
            shapes = getattr(position, "shapes", [position])
            corners = np.vstack([np.asarray(sh.shapely_object.bounds, dtype=float).reshape(2, 2) for sh in shapes])
            (x0, y0), (x1, y1) = corners.min(axis=0) - 1e-6, corners.max(axis=0) + 1e-6
            box = (float(x0), float(x1), float(y0), float(y1))
        except (AttributeError, ValueError, TypeError):
            pass  # a shape without a bound: its own test decides
    return (t0, t1, *box)


def goal_of(goal_region: Any, dt: float, step0: int) -> Goal:
    """The planning problem's goal as a :class:`~avctl.road.traffic.Goal`: its own test, of the
    state :func:`solution_state` writes, at the file's time steps (``step0`` at run time 0)."""

    # What no state outside of can reach a goal state: its time steps, its region's bounding box
    # (commonroad-io's own test deep-copies the goal at each call: 1 ms, a step's whole budget).
    bounds = [_outer_bounds(st) for st in goal_region.state_list]

    def reached(k: int, x: float, y: float, psi: float, v: float) -> bool:
        if not any(t0 <= k <= t1 and x0 <= x <= x1 and y0 <= y <= y1 for t0, t1, x0, x1, y0, y1 in bounds):
            return False
        try:
            return bool(goal_region.is_reached(solution_state(k, x, y, psi, v)))
        except (AttributeError, ValueError):
            return False

    lo, hi, speeds, centre, parts = math.inf, -math.inf, None, None, []
    for s in goal_region.state_list:
        ts = getattr(s, "time_step", None)
        if ts is not None:
            lo, hi = min(lo, (ts.start - step0) * dt), max(hi, (ts.end - step0) * dt)
        vel = getattr(s, "velocity", None)
        if vel is not None and hasattr(vel, "start"):
            speeds = (float(vel.start), float(vel.end))
        pos = getattr(s, "position", None)
        if pos is not None and centre is None:
            shapes = getattr(pos, "shapes", [pos])
            c = getattr(shapes[0], "center", None)
            if c is not None:
                centre = (float(c[0]), float(c[1]))
    if lo == math.inf:
        lo, hi = 0.0, math.inf
    parts.append(f"t in [{lo:g}, {hi:g}] s")
    if speeds:
        parts.append(f"v in [{speeds[0]:g}, {speeds[1]:g}] m/s")
    if centre:
        parts.append(f"region near ({centre[0]:.1f}, {centre[1]:.1f})")
    has_position = any(getattr(s, "position", None) is not None for s in goal_region.state_list)
    return Goal(reached, (lo, hi), centre, ", ".join(parts), speeds, has_position=has_position, dt_s=dt, step0=step0)


def region_span_s(goal_region: Any, path: Path, step_m: float = 0.5) -> tuple[float | None, float | None]:
    """Where along the path [m] it first enters the goal region's position and leaves it again
    (the last station of that stretch inside), or (None, None) (no position given, or one the path
    misses)."""
    shapes = [st.position for st in goal_region.state_list if getattr(st, "position", None) is not None]
    stations = np.arange(0.0, path.length_m, step_m)
    xs, ys = path.position(stations)
    entry = None
    for s, x, y in zip(stations, xs, ys, strict=True):
        inside = any(shape.contains_point(np.array([x, y])) for shape in shapes)
        if inside and entry is None:
            entry = float(s)
        elif not inside and entry is not None:
            return entry, float(s) - step_m
    return entry, None if entry is None else float(stations[-1])


def off_the_road(network: Any, points: np.ndarray, centre: tuple[float, float]) -> bool:
    """Whether a goal centre lies on no lanelet and farther than ``GOAL_ON_PATH_M`` from the path."""
    if network.find_lanelet_by_position([np.asarray(centre, dtype=float)])[0]:
        return False
    return foot_on_polyline(points, np.asarray(centre, dtype=float))[1] > GOAL_ON_PATH_M


def goal_heading_of(goal_region: Any) -> float | None:
    """The middle of the goal's orientation interval, if it gives one [rad]."""
    for st in goal_region.state_list:
        if getattr(st, "orientation", None) is not None:
            return exact_value(st.orientation)
    return None
