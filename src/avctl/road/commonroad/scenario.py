"""A :class:`~avctl.road.scenario.Scenario` from a CommonRoad file's planning problem (see the
package's doc): reading, route, reference path, lanes, goal, speed and road users put together.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from avctl.errors import ScenarioError
from avctl.imports import solution_checker
from avctl.road.area import RoadArea
from avctl.road.commonroad.goals import GOAL_ON_PATH_M, goal_heading_of, goal_of, off_the_road, region_span_s
from avctl.road.commonroad.lanes import build_lane_map
from avctl.road.commonroad.reading import LOG, exact_value, open_scenario, quietly, start_state_of
from avctl.road.commonroad.reference import eased_path, path_points, path_to_goal, smoothed_path
from avctl.road.commonroad.road_users import recorded_traffic
from avctl.road.commonroad.route import alternative_routes, candidate_routes, onward_route, routing_problem
from avctl.road.commonroad.speed import reference_speed_profile, speed_limits
from avctl.road.lanes import DEFAULT_LANE_WIDTH_M
from avctl.road.path import Path
from avctl.road.scenario import Scenario, StartState
from avctl.road.traffic import Goal


def load_commonroad(
    file: str | FsPath,
    turning_radius_m: float = 4.2,
    speed_kph: float | None = None,
    problem_id: int | None = None,
    others: tuple[Any, ...] = (),
    car_width_m: float = 1.85,
    car_front_m: float = 2.1,
    ease: bool = True,
) -> Scenario:
    """A :class:`~avctl.road.scenario.Scenario` from a CommonRoad file (see the module doc) for one
    of its planning problems (``problem_id``; default the first); ``turning_radius_m`` is the
    controller's car's (the smoothing's target) [m], ``speed_kph`` overrides the reference speed,
    ``others`` are dynamic obstacles beside the file's own (the solutions of its other planning
    problems, driven before this one); ``car_width_m`` and ``car_front_m`` (the car's front end
    ahead of its reference point) [m] bound the eased line within the lanes (:func:`eased_path`; off
    with ``ease=False``: the route's centre line as mapped)."""
    file = FsPath(file)
    cr, problems = open_scenario(file)
    if not problems.planning_problem_dict:
        raise ScenarioError(f"{file}: no planning problem (where does the car start?)")
    if problem_id is None:
        problem_id = min(problems.planning_problem_dict)
    if problem_id not in problems.planning_problem_dict:
        ids = ", ".join(map(str, sorted(problems.planning_problem_dict)))
        raise ScenarioError(f"{file}: no planning problem {problem_id} (it has: {ids})")
    problem = problems.planning_problem_dict[problem_id]
    start = start_state_of(file, problem.initial_state)
    step0 = int(exact_value(getattr(problem.initial_state, "time_step", 0)))
    network = cr.lanelet_network
    asked = goal_of(problem.goal, float(cr.dt), step0)
    candidates = candidate_routes(network, routing_problem(network, problem, start, file), start, file)
    main = _along(network, candidates[0], problem, start, asked, file, turning_radius_m, speed_kph, car_width_m,
                  car_front_m, ease)  # fmt: skip
    path, lanes, speed, why, goal, route_ids = main.path, main.lanes, main.speed, main.why, main.goal, main.route_ids
    v_min = max(float(np.min(speed.values)), 1.0)
    duration = 1.3 * path.length_m / v_min + 10.0
    if math.isfinite(goal.time_s[1]):
        duration = max(duration, goal.time_s[1] + 5.0)
    traffic = recorded_traffic(cr, start, step0, others)
    several = len(problems.planning_problem_dict) > 1
    scenario = Scenario(
        name=str(cr.scenario_id) + (f" #{problem_id}" if several else ""),
        description=(
            f"CommonRoad {file.name}"
            + (f", planning problem {problem_id}" if several else "")
            + f": lanelets {route_ids}, {len(traffic)} other road users, "
            f"speed from {why}; goal {goal.description}"
        ),
        path=path,
        speed_mps=speed,
        speed_along="s",
        duration_s=min(duration, 600.0),
        initial_speed_mps=start.speed_mps,
        start=start,
        traffic=traffic,
        goal=goal,
        road_end_s=path.length_m,
        lanes=lanes,
        speed_limit_mps=main.limits,
        options_used=("speed_kph",),
        source=(cr, problems, problem.planning_problem_id),
    )
    parts = [_along(network, c, problem, start, asked, file, turning_radius_m, speed_kph, car_width_m, car_front_m,
                    ease) for c in alternative_routes(network, candidates, start, asked)]  # fmt: skip
    alternatives = tuple(
        dataclasses.replace(scenario, path=p.path, lanes=p.lanes, speed_mps=p.speed, goal=p.goal,
                            road_end_s=p.path.length_m, speed_limit_mps=p.limits)
        for p in parts
    )  # fmt: skip
    if alternatives:
        LOG.info("%d other routes the goal allows: lanelets %s", len(alternatives), [p.route_ids for p in parts])
    area = _road_area(cr, [scenario.path, *(a.path for a in alternatives)])
    alternatives = tuple(dataclasses.replace(a, road_area=area) for a in alternatives)
    return dataclasses.replace(scenario, alternatives=alternatives, road_area=area)


AREA_MARGIN_M = 30.0
"""The road's area is rastered this far around the routes' paths [m] (farther than a plan reaches aside)."""
BOUNDARY_TIME_S = 20.0
"""The checker's road boundary is given this long to build (20-90 ms on the corpus; on one map of
200 it never returned) [s]; past it, or where it fails, the lanelets' union stands in."""


def _road_area(cr: Any, paths: list[Path]) -> RoadArea:
    """The road near the routes' ``paths`` as CommonRoad's checker has it (its road boundary's
    triangles, built in a forked child within ``BOUNDARY_TIME_S``: :meth:`RoadArea.of_boundary`),
    else the lanelets' union (:meth:`RoadArea.of_polygons`); and where a path leaves the lanelets
    (a start that joins its route, a goal off every lanelet), a lane's width around it."""
    from avctl.forking import contained

    xy = np.vstack([np.column_stack([p.x, p.y]) for p in paths])
    (x0, y0), (x1, y1) = xy.min(axis=0) - AREA_MARGIN_M, xy.max(axis=0) + AREA_MARGIN_M
    box = (float(x0), float(x1), float(y0), float(y1))
    try:
        solution_checker()  # its modules, imported here, not in the child each time
        triangles = contained(lambda: _boundary_triangles(cr, box), time.monotonic() + BOUNDARY_TIME_S)
        area = RoadArea.of_boundary(triangles, box)
    except Exception as exc:  # noqa: BLE001 - the checker's own failure on the map: the lanelets instead
        LOG.info("the road boundary not built (%s: %s): the lanelets' union instead", type(exc).__name__, exc)
        area = RoadArea.of_polygons(_lanelet_polygons(cr.lanelet_network, box), box)
    strips = [strip for p in paths for strip in _off_the_lanelets(p, area)]
    return area.with_road(strips) if strips else area


def _boundary_triangles(cr: Any, box: tuple[float, float, float, float]) -> list[np.ndarray]:
    """The triangles of CommonRoad's road boundary (the drivability checker's, as its solution
    checker builds it) that reach into ``box``."""
    from commonroad_dc.boundary import construction

    with quietly():
        boundary = construction.construct(cr, ["section_triangles", "triangulation"])
    x0, x1, y0, y1 = box
    out = []
    for triangle in boundary["triangulation"].unpack():
        v = np.asarray(triangle.vertices(), dtype=float)
        lo, hi = v.min(axis=0), v.max(axis=0)
        if hi[0] >= x0 and lo[0] <= x1 and hi[1] >= y0 and lo[1] <= y1:
            out.append(v)
    return out


def _lanelet_polygons(network: Any, box: tuple[float, float, float, float]) -> list[np.ndarray]:
    """The lanelets' polygons that reach into ``box``."""
    x0, x1, y0, y1 = box
    polygons = []
    for lanelet in network.lanelets:
        v = np.vstack([np.asarray(lanelet.left_vertices, dtype=float), np.asarray(lanelet.right_vertices)[::-1]])
        lo, hi = v.min(axis=0), v.max(axis=0)
        if hi[0] >= x0 and lo[0] <= x1 and hi[1] >= y0 and lo[1] <= y1:
            polygons.append(v)
    return polygons


OFF_REACH_M = 5.0
"""Where a path leaves the lanelets, its lane-wide strip starts and ends this much sooner and
later [m], and runs on this far past a path's end off them: a car's corners leave before its
reference point does (measured: a path to a bay beside the road had its car's front corner off the
road's area 4 m before its centre line left the lane)."""


def _off_the_lanelets(path: Path, area: RoadArea, step_m: float = 1.0) -> list[np.ndarray]:
    """Quads a lane wide around each ``step_m`` of ``path`` within ``OFF_REACH_M`` of where it is
    off ``area`` (and past its end, where that is off)."""
    s = np.arange(0.0, path.length_m + OFF_REACH_M, step_m)
    x, y = (np.asarray(c) for c in path.position(np.minimum(s, path.length_m)))
    h = np.asarray(path.heading_at(np.minimum(s, path.length_m)))
    beyond = np.maximum(s - path.length_m, 0.0)  # past the end, straight on along its heading
    x, y = x + beyond * np.cos(h), y + beyond * np.sin(h)
    off = np.array([not area.contains(float(a), float(b)) for a, b in zip(x, y, strict=True)])
    reach = int(math.ceil(OFF_REACH_M / step_m))
    off = np.convolve(off, np.ones(2 * reach + 1), mode="same") > 0  # within the reach of one off
    off &= (s <= path.length_m) | off[np.flatnonzero(s <= path.length_m)[-1]]  # past the end: where it ends off
    half = 0.5 * DEFAULT_LANE_WIDTH_M
    quads = []
    for k in np.flatnonzero(off[:-1] & off[1:]):
        n0 = np.array([-math.sin(h[k]), math.cos(h[k])]) * half
        n1 = np.array([-math.sin(h[k + 1]), math.cos(h[k + 1])]) * half
        p0, p1 = np.array([x[k], y[k]]), np.array([x[k + 1], y[k + 1]])
        quads.append(np.array([p0 + n0, p1 + n1, p1 - n1, p0 - n0]))
    return quads


@dataclass(frozen=True)
class _RouteParts:
    """A route made ready to drive: its reference path, lanes, speed reference (and where that
    came from), the goal as seen along it, its lanelets and posted limits."""

    path: Path
    lanes: Any
    speed: Any
    why: str
    goal: Goal
    route_ids: list[int]
    limits: Any


def _along(network: Any, route: tuple[np.ndarray, list[int]], problem: Any, start: StartState, goal: Goal,
           file: FsPath, turning_radius_m: float, speed_kph: float | None, car_width_m: float, car_front_m: float,
           ease: bool) -> _RouteParts:  # fmt: skip
    """A route (its centre line and lanelets) made ready to drive (:class:`_RouteParts`): run on
    along the map, the reference path from behind the car (to a goal off every lanelet when there
    is one), smoothed to the turning radius, its lanes, eased within them, the speed reference,
    the goal's stations along it and the posted limits."""
    ref_xy, route_ids = onward_route(network, route[0], route[1])
    points, s_on_route = path_points(ref_xy, start)
    if goal.centre_xy is not None and off_the_road(network, points, goal.centre_xy):
        heading = goal_heading_of(problem.goal)
        leg = path_to_goal(points, s_on_route, start, np.asarray(goal.centre_xy), heading)
        if leg is not None:
            LOG.info("the goal lies off every lanelet: the path leaves the route for it")
            points = leg
    path = smoothed_path(points, turning_radius_m, file)
    lanes = build_lane_map(network, route_ids, path)
    if ease:
        centre_line = path
        path, on, eased = eased_path(path, lanes, 0.5 * car_width_m, car_front_m)
        if path is not centre_line:  # the lanes, as seen from the eased line
            lanes = build_lane_map(network, route_ids, path, (on, eased))
    entry, leave = region_span_s(problem.goal, path)
    speed, why = reference_speed_profile(network, route_ids, path, start, goal, speed_kph, entry)
    if goal.centre_xy is not None:
        on_path = path.project(*goal.centre_xy)
        if abs(on_path.lateral_error_m) < GOAL_ON_PATH_M:
            goal = dataclasses.replace(goal, s_m=on_path.s_m, entry_s_m=entry, exit_s_m=leave)
    return _RouteParts(path, lanes, speed, why, goal, route_ids, speed_limits(network, route_ids, path))
