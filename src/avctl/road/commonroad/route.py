"""The route: commonroad-route-planner's lanelet routes from the start to the goal, and the one the
car drives (:func:`_route_key`), run on along the map past its last lanelet.
"""

from __future__ import annotations

import copy
import logging
import math
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from avctl.errors import ConfigError, ScenarioError
from avctl.imports import without
from avctl.road.commonroad.reading import LOG, quietly
from avctl.road.commonroad.reference import arc_lengths, foot_on_polyline, hermite_segment
from avctl.road.scenario import StartState

ONWARD_M = 50.0
"""The route runs on along the map past its last lanelet this far, where the map goes on [m]."""
ROUTE_HEADING_MAX_RAD = math.pi / 4
"""A candidate route whose direction where the car meets it differs more runs across the car."""
ROUTE_DECEL_MPS2 = 3.0
"""A candidate route whose corners ask more braking of the initial speed than this is taken only
when every route does (a firm but ordinary stop) [m/s^2]."""
ROUTE_LATERAL_ACCEL_MPS2 = 4.0
"""Lateral acceleration at which the route choice takes the corners (a brisk driver's) [m/s^2]."""
BLEND_M = 3.0
"""Where the route's line and a successor's centre line meet at an angle, this much of each is
replaced by a curve tangent to both [m] (the route planner's line is smoothed, the centre line is
not: measured, a 22 deg corner on DEU_AAH-4, a curvature of 1.7 1/m no car can steer)."""
BLEND_ANGLE_RAD = math.radians(3.0)
"""A join turning more than this is blended."""


def _lanelet_heading(lanelet: Any, xy: np.ndarray) -> tuple[float, float]:
    """(distance from ``xy`` to the lanelet's centre line, the centre line's heading there)."""
    c = np.asarray(lanelet.center_vertices, dtype=float)
    if len(c) < 2:
        return math.inf, 0.0
    seg = np.diff(c, axis=0)
    rel = xy - c[:-1]
    u = np.clip(np.einsum("ij,ij->i", rel, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
    d = np.hypot(*(c[:-1] + u[:, None] * seg - xy).T)
    i = int(np.argmin(d))
    return float(d[i]), math.atan2(seg[i, 1], seg[i, 0])


def routing_problem(network: Any, problem: Any, start: StartState, file: FsPath) -> Any:
    """The planning problem to route with: as given when the start is on a lanelet; else a copy
    whose start is moved onto the nearest lanelet that runs within 90 deg of the car's heading."""
    xy = np.array([start.x_m, start.y_m])
    if network.find_lanelet_by_position([xy])[0]:
        return problem
    best: tuple[float, Any] | None = None
    for lanelet in network.lanelets:
        d, h = _lanelet_heading(lanelet, xy)
        if abs(math.remainder(h - start.psi_rad, 2 * math.pi)) < math.pi / 2 and (best is None or d < best[0]):
            best = (d, lanelet)
    if best is None:
        raise ScenarioError(f"{file}: no lanelet runs the car's way near its start {xy.round(2).tolist()}")
    c = np.asarray(best[1].center_vertices, dtype=float)
    nearest = c[int(np.argmin(np.hypot(*(c - xy).T)))]
    moved = copy.deepcopy(problem)
    moved.initial_state.position = nearest
    LOG.info("start %s is on no lanelet: routing from lanelet %s, %.1f m away", xy, best[1].lanelet_id, best[0])
    return moved


Route = tuple[np.ndarray, list[int]]
"""A route: its centre line (points in driving order) and its lanelets' ids."""


def candidate_routes(network: Any, problem: Any, start: StartState, file: FsPath) -> list[Route]:
    """commonroad-route-planner's reference paths for the planning problem, best first as
    :func:`_route_key` ranks them (the first is the one the car drives; the others, where they
    take other lanelets, are the routes a planner may search too)."""
    try:
        ReferencePathPlanner, RoutePlanner = _route_planners()
    except ImportError:
        raise ConfigError("CommonRoad routes need commonroad-route-planner: pip install 'avctl[commonroad]'") from None
    try:
        with quietly():
            routes = RoutePlanner(network, problem, logging_level=logging.CRITICAL).plan_routes()
            planner = ReferencePathPlanner(network, problem, routes, logging_level=logging.CRITICAL)
            candidates = planner.plan_all_reference_paths()[0]
    except (ValueError, KeyError, IndexError) as exc:
        raise ScenarioError(f"{file}: no route from the start to the goal ({exc})") from None
    candidates = [c for c in candidates if len(np.asarray(c.reference_path)) >= 2]
    if not candidates:
        raise ScenarioError(f"{file}: no route from the start to the goal")
    ranked = sorted(candidates, key=lambda c: _route_key(c, start))
    return [(np.asarray(c.reference_path, dtype=float), [int(i) for i in c.lanelet_ids]) for c in ranked]


MAX_ALTERNATIVES = 3
"""Other routes a planner may search, at most (each costs it a pass when the first finds no way)."""
BRANCH_SLACK_M = 30.0
"""A goal of time alone: branches are searched this far beyond what the car can reach before its
window closes [m]."""
BRANCH_ACCEL_MPS2 = 3.0
"""... at this acceleration from its initial speed [m/s^2]."""
BRANCH_LEAVES_MAX = 12
"""Branches walked, at most."""


def alternative_routes(network: Any, candidates: list[Route], start: StartState, goal: Any) -> list[Route]:
    """Other routes than the first that the goal allows, at most ``MAX_ALTERNATIVES``: for a goal
    region, the route planner's other reference paths (other lanelets to it); for a goal of time
    alone, where the car need only be on the road when it comes, every branch at a junction it can
    reach before the window closes (:func:`_branches`)."""
    first = candidates[0][1]
    if goal.has_position:
        others = [c for c in candidates[1:] if set(c[1]) != set(first)]
    else:
        t_end = goal.time_s[1] if math.isfinite(goal.time_s[1]) else 10.0
        reach = (start.speed_mps + 0.5 * BRANCH_ACCEL_MPS2 * t_end) * t_end + BRANCH_SLACK_M
        others = [(_centre_line(network, ids), ids) for ids in _branches(network, start, reach)]
        # A branch the first route takes is no other route (its lanelets within reach are the first's).
        others = [c for c in others if not set(c[1]) <= set(first)]
    distinct: list[Route] = []
    for c in others:
        if all(set(c[1]) != set(d[1]) for d in distinct):
            distinct.append(c)
    return distinct[:MAX_ALTERNATIVES]


def _branches(network: Any, start: StartState, reach_m: float) -> list[list[int]]:
    """Every sequence of lanelets along their successors from the lanelet the car is on (running
    its way), until ``reach_m`` ahead of it or the map's end: the ways a junction offers (at most
    ``BRANCH_LEAVES_MAX``)."""
    xy = np.array([start.x_m, start.y_m])
    under = network.find_lanelet_by_position([xy])[0]

    def its_way(i: int) -> bool:
        heading = _lanelet_heading(network.find_lanelet_by_id(i), xy)[1]
        return abs(math.remainder(heading - start.psi_rad, 2 * math.pi)) < ROUTE_HEADING_MAX_RAD

    first = [i for i in under if its_way(i)]
    leaves: list[list[int]] = []

    def walk(ids: list[int], ahead: float) -> None:
        lanelet = network.find_lanelet_by_id(ids[-1])
        nexts = [i for i in (lanelet.successor or []) if i not in ids and network.find_lanelet_by_id(i) is not None]
        if ahead >= reach_m or not nexts or len(leaves) >= BRANCH_LEAVES_MAX:
            leaves.append(ids)
            return
        for i in nexts:
            if len(leaves) < BRANCH_LEAVES_MAX:
                walk(
                    [*ids, int(i)],
                    ahead + float(arc_lengths(np.asarray(network.find_lanelet_by_id(i).center_vertices))[-1]),
                )

    for i in first:
        c = np.asarray(network.find_lanelet_by_id(i).center_vertices, dtype=float)
        s_car, _ = foot_on_polyline(c, xy)
        walk([int(i)], float(arc_lengths(c)[-1]) - s_car)
    return leaves


def _centre_line(network: Any, ids: list[int]) -> np.ndarray:
    """The centre line along lanelets ``ids`` (each a successor of the one before), the corners
    where they meet blended (:func:`_blended`)."""
    line = np.asarray(network.find_lanelet_by_id(ids[0]).center_vertices, dtype=float)
    for i in ids[1:]:
        c = np.asarray(network.find_lanelet_by_id(i).center_vertices, dtype=float)
        heading = math.atan2(*(line[-1] - line[-2])[::-1])
        if abs(math.remainder(math.atan2(*(c[1] - c[0])[::-1]) - heading, 2 * math.pi)) > BLEND_ANGLE_RAD:
            line = _blended(line, c)
        else:
            line = np.vstack([line, c[1:]])
    return line


def _route_planners() -> tuple[Any, Any]:
    """commonroad-route-planner's ReferencePathPlanner and RoutePlanner, without its plotting
    (:mod:`avctl.imports`; it draws a failed choice, a branch avctl's use never takes)."""
    with without("commonroad_route_planner.utility.visualization"):
        from commonroad_route_planner.reference_path_planner import ReferencePathPlanner
        from commonroad_route_planner.route_planner import RoutePlanner
    return ReferencePathPlanner, RoutePlanner


def _route_key(route: Any, start: StartState) -> tuple[bool, bool, int, float]:
    """Rank of a candidate route, best first: one that runs the car's way (heading within
    ``ROUTE_HEADING_MAX_RAD`` where the car meets it), that the car can enter from its initial
    speed braking no harder than ``ROUTE_DECEL_MPS2`` for corners taken at
    ``ROUTE_LATERAL_ACCEL_MPS2``, then the fewest lane changes, then the shortest. Without the
    second test a goal that is only a time interval picks the shortest route, even a hairpin that
    begins under a fast car."""
    xy = np.asarray(route.reference_path, dtype=float)
    length = arc_lengths(xy)
    s_car, _ = foot_on_polyline(xy, np.array([start.x_m, start.y_m]))
    i = int(np.clip(np.searchsorted(length, s_car), 1, len(xy) - 1))
    heading = math.atan2(*(xy[i] - xy[i - 1])[::-1])
    wrong_way = abs(math.remainder(heading - start.psi_rad, 2 * math.pi)) > ROUTE_HEADING_MAX_RAD
    return (
        wrong_way,
        _entry_decel(xy, length, s_car, start.speed_mps) > ROUTE_DECEL_MPS2,
        int(route.num_lane_change_actions),
        float(length[-1]),
    )


def _entry_decel(xy: np.ndarray, length: np.ndarray, s_car: float, v0: float) -> float:
    """The deceleration the route's corners ahead ask of a car at ``s_car`` driving ``v0``:
    max over points ahead of (v0^2 - a_lat / kappa) / (2 ds) [m/s^2]; the curvature from the
    circle through neighbouring points 2 m apart."""
    if len(xy) < 3:
        return 0.0
    s = np.arange(0.0, length[-1], 2.0)
    pts = np.column_stack([np.interp(s, length, xy[:, 0]), np.interp(s, length, xy[:, 1])])
    if len(pts) < 3:
        return 0.0
    a, b = pts[1:-1] - pts[:-2], pts[2:] - pts[1:-1]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    chord = np.hypot(*(pts[2:] - pts[:-2]).T)
    kappa = 2.0 * np.abs(cross) / np.maximum(np.hypot(*a.T) * np.hypot(*b.T) * chord, 1e-9)
    ahead = s[1:-1] > s_car
    v_corner_sq = ROUTE_LATERAL_ACCEL_MPS2 / np.maximum(kappa[ahead], 1e-9)
    ds = np.maximum(s[1:-1][ahead] - s_car, 1.0)
    return float(np.max((v0**2 - v_corner_sq) / (2.0 * ds), initial=0.0))


def _turn(lanelet: Any, heading: float) -> float:
    """How far a lanelet's first 10 m turn from ``heading`` [rad]."""
    c = np.asarray(lanelet.center_vertices, dtype=float)
    ahead = c[min(len(c) - 1, int(np.searchsorted(arc_lengths(c), 10.0)))]
    return abs(math.remainder(math.atan2(*(ahead - c[0])[::-1]) - heading, 2 * math.pi))


def onward_route(network: Any, ref_xy: np.ndarray, route_ids: list[int]) -> tuple[np.ndarray, list[int]]:
    """The route's centre line and lanelets run on along the map's successors, each the one that
    turns least, for ``ONWARD_M`` or to the end of the map: the road does not end where the route
    planner's route does (measured: on USA_Peach the route stops 5 m into a goal region that runs
    on for 60 m, and the car, braking for a road end that is not there, missed the goal's step)."""
    ids, points = list(route_ids), [ref_xy]
    end = ref_xy[-1]
    heading = math.atan2(*(ref_xy[-1] - ref_xy[-2])[::-1])
    lanelet = network.find_lanelet_by_id(ids[-1])
    added = 0.0
    while added < ONWARD_M and lanelet is not None and lanelet.successor:
        options = [network.find_lanelet_by_id(i) for i in lanelet.successor]
        options = [o for o in options if o is not None and o.lanelet_id not in ids]
        if not options:
            break

        turns = [_turn(o, heading) for o in options]
        lanelet = options[int(np.argmin(turns))]
        c = np.asarray(lanelet.center_vertices, dtype=float)
        if math.hypot(*(c[0] - end)) > 1.0 or len(c) < 2:  # not joined where the route ends
            break
        if abs(math.remainder(math.atan2(*(c[1] - c[0])[::-1]) - heading, 2 * math.pi)) > BLEND_ANGLE_RAD:
            points = [_blended(np.vstack(points), c)]
        else:
            points.append(c[1:])
        ids.append(int(lanelet.lanelet_id))
        added += float(arc_lengths(c)[-1])
        end, heading = c[-1], math.atan2(*(c[-1] - c[-2])[::-1])
    return np.vstack(points), ids


def _blended(line: np.ndarray, onward: np.ndarray) -> np.ndarray:
    """``line`` run on along ``onward`` (which starts where it ends), the corner where they meet
    replaced by a Hermite curve tangent to both ``BLEND_M`` either side (less where either is
    shorter)."""
    la, lb = arc_lengths(line), arc_lengths(onward)
    cut_a, cut_b = min(BLEND_M, 0.5 * la[-1]), min(BLEND_M, 0.5 * lb[-1])
    p0 = np.array([np.interp(la[-1] - cut_a, la, line[:, 0]), np.interp(la[-1] - cut_a, la, line[:, 1])])
    p1 = np.array([np.interp(cut_b, lb, onward[:, 0]), np.interp(cut_b, lb, onward[:, 1])])
    t0, t1 = line[-1] - p0, p1 - onward[0]
    t0, t1 = t0 / max(float(np.hypot(*t0)), 1e-12), t1 / max(float(np.hypot(*t1)), 1e-12)
    curve = hermite_segment(p0, t0, p1, t1)
    return np.vstack([line[la < la[-1] - cut_a - 1e-6], curve, onward[lb > cut_b + 1e-6]])
