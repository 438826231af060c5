"""CommonRoad scenario files (``avctl run path/to/scenario.xml``; ``pip install avctl[commonroad]``).

Read with ``commonroad-io``: the first planning problem's initial state gives where the car starts
(position, heading, speed). The route runs from the lanelet under the initial position along
successor lanelets to a goal lanelet (when the goal names lanelets, breadth-first to the nearest
one), or else to the end of the successor chain (first successor at forks); its centre lines,
joined and smoothed, are the reference path. The speed reference is the initial speed, capped by
any MAX_SPEED sign on the route's lanelets from that lanelet on. Other traffic is ignored for now.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from avctl.errors import ConfigError, ScenarioError
from avctl.road.path import Path
from avctl.road.profile import Profile
from avctl.road.scenario import Scenario

SMOOTHING_M = 0.01
"""RMS distance allowed between the reference path and the lanelets' centre vertices [m]."""


def _open(path: FsPath):  # type: ignore[no-untyped-def]
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise ConfigError("CommonRoad scenario files need commonroad-io: pip install 'avctl[commonroad]'") from None
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file")
    try:
        return CommonRoadFileReader(str(path)).open()
    except Exception as exc:  # noqa: BLE001 - the reader raises many kinds for a bad file
        raise ScenarioError(f"{path}: not a readable CommonRoad file ({type(exc).__name__}: {exc})") from None


def _route(network: Any, start: int, goals: set[int]) -> list[int]:
    """Lanelet ids from ``start`` to the nearest goal, or along first successors to the end."""
    if goals:
        parent: dict[int, int | None] = {start: None}
        queue = deque([start])
        while queue:
            lid = queue.popleft()
            if lid in goals:
                route = [lid]
                while parent[route[-1]] is not None:
                    route.append(parent[route[-1]])  # type: ignore[arg-type]
                return route[::-1]
            for nxt in network.find_lanelet_by_id(lid).successor or []:
                if nxt not in parent:
                    parent[nxt] = lid
                    queue.append(nxt)
    route, seen = [start], {start}
    while True:
        successors = network.find_lanelet_by_id(route[-1]).successor or []
        nxt = next((s for s in successors if s not in seen), None)
        if nxt is None:
            return route
        route.append(nxt)
        seen.add(nxt)


def _speed_limit(network: Any, lanelet_id: int) -> float:
    """The smallest MAX_SPEED sign on a lanelet [m/s], or inf."""
    limit = math.inf
    for sign_id in network.find_lanelet_by_id(lanelet_id).traffic_signs or []:
        for element in network.find_traffic_sign_by_id(sign_id).traffic_sign_elements:
            if element.traffic_sign_element_id.name == "MAX_SPEED" and element.additional_values:
                try:
                    limit = min(limit, float(element.additional_values[0]))
                except ValueError:
                    continue
    return limit


def load_commonroad(file: str | FsPath) -> Scenario:
    """A :class:`~avctl.road.scenario.Scenario` from a CommonRoad file (see the module doc)."""
    file = FsPath(file)
    cr, problems = _open(file)
    if not problems.planning_problem_dict:
        raise ScenarioError(f"{file}: no planning problem (where does the car start?)")
    problem = problems.planning_problem_dict[min(problems.planning_problem_dict)]
    init = problem.initial_state
    try:
        position = np.asarray(init.position, dtype=float).reshape(2)
        heading, speed = float(init.orientation), float(init.velocity)
    except (AttributeError, TypeError, ValueError):
        raise ScenarioError(f"{file}: the initial state needs an exact position, orientation and velocity") from None
    network = cr.lanelet_network
    under = network.find_lanelet_by_position([position])[0]
    if not under:
        raise ScenarioError(f"{file}: the initial position {position.tolist()} is on no lanelet")
    goal_lanelets = {lid for ids in (problem.goal.lanelets_of_goal_position or {}).values() for lid in ids}
    route = _route(network, under[0], goal_lanelets)
    points, starts = [], []
    for lid in route:
        vertices = np.asarray(network.find_lanelet_by_id(lid).center_vertices, dtype=float)
        if points and np.allclose(points[-1][-1], vertices[0]):
            vertices = vertices[1:]
        starts.append(sum(len(p) for p in points))
        points.append(vertices)
    xy = np.concatenate(points)
    # Start the path at the vertex nearest the car, so that s = 0 is where it stands.
    first = int(np.argmin(np.hypot(*(xy[: len(points[0])] - position).T)))
    xy = xy[first:]
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-6])
    path = Path(xy[keep, 0], xy[keep, 1], smoothing_m=SMOOTHING_M)
    proj = path.project(float(position[0]), float(position[1]), heading)
    # Speed: the initial speed, capped by the signs of each lanelet from where it begins on the path.
    knots, values = [0.0], [speed]
    for lid, start in zip(route, starts, strict=True):
        limit = _speed_limit(network, lid)
        if math.isfinite(limit):
            vx, vy = xy[max(start - first, 0)] if start - first < len(xy) else xy[-1]
            s_at = path.project(float(vx), float(vy)).s_m
            s_at = max(s_at, knots[-1] + 0.02)
            knots += [s_at - 0.01, s_at]  # a step at the lanelet's start
            values += [values[-1], min(speed, limit)]
    speed_profile = (
        Profile(np.array(knots), np.array(values), "speed") if len(knots) > 1 else Profile.constant(speed, "speed")
    )
    if speed <= 0:
        raise ScenarioError(f"{file}: the initial speed must be > 0, got {speed}")
    return Scenario(
        name=str(cr.scenario_id),
        description=f"CommonRoad {file.name}: lanelets {route}, other traffic ignored",
        path=path,
        speed_mps=speed_profile,
        speed_along="s",
        duration_s=1.2 * path.length_m / speed + 5.0,
        initial_speed_mps=speed,
        initial_lateral_offset_m=proj.lateral_error_m,
        initial_heading_offset_rad=proj.heading_error_rad,
    )
