"""CommonRoad scenario files (``avctl run path/to/scenario.xml``; ``pip install avctl[commonroad]``).

Read with ``commonroad-io``; the first planning problem poses the question:

* **Start.** The car starts exactly at the planning problem's initial state: position, orientation,
  speed (a standing start included), yaw rate and side slip.
* **Route.** ``commonroad-route-planner`` (the CommonRoad team's) plans the lanelet routes from
  the lanelets under the start to the goal and picks, of those that run the car's way and whose
  corners the car can brake for from its initial speed, the one with the fewest lane changes,
  then the shortest. A start on no lanelet routes from the nearest lanelet
  that runs the car's way; the car drives onto it.
* **Reference path.** The route's centre line, from just behind the car (a car more than
  ``JOIN_DISTANCE_M`` off it first joins it along a tangent curve; a goal off every lanelet is
  left for along another, :func:`_to_goal`, unless it faces back), smoothed until its radius
  is nowhere below the car's turning radius (least smoothing first, up to ``SMOOTHING_MAX_M`` RMS);
  what is still tighter is reported by the run (:meth:`avctl.road.path.Path.tighter_than`). Then,
  for the declared car's limits (``commonroad.keep_declared_limits``), eased within its lanes
  (:func:`_eased`): where the centre line's
  curvature steps (a junction's turn into a straight, a lanelet joint), the line the car drives
  leaves it by up to a few decimetres, so that its curvature changes at half the rate and a car
  whose steering is slow (the declared car's 0.4 rad/s) takes the turn at a driver's speed.
* **Speed.** The goal's speed interval (its middle), else the speed that reaches the goal region
  at the middle of its time interval along the route (held after a launch from the initial speed
  at ``GOAL_LAUNCH_ACCEL_MPS2``; the controller's arrival cap does the timing), else the initial
  speed, or
  ``DEFAULT_SPEED_KPH`` when that is near zero. Capped per lanelet by MAX_SPEED signs, else by
  ``DEFAULT_LIMIT_KPH`` for its lanelet type (none for untyped lanelets); the planner then caps it
  by curvature, steering and friction. ``--set scenario.speed_kph=`` overrides it.
* **Other road users** (:class:`~avctl.road.traffic.Traffic`): every dynamic and static obstacle
  with its trajectory; collisions are judged by ``commonroad-drivability-checker``.
* **Goal** (:class:`~avctl.road.traffic.Goal`): the planning problem's goal region's own test
  (position, time, speed, orientation, as given), at the file's time step.

commonroad-io's console messages (format deprecations and the like) go to the ``avctl.commonroad``
logger, which ``avctl run`` writes to ``run.log`` in the run's directory.
"""

from __future__ import annotations

import atexit
import contextlib
import copy
import dataclasses
import gc
import io
import logging
import math
import warnings
from collections.abc import Iterator
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from avctl.errors import ConfigError, ScenarioError
from avctl.road.lanes import DEFAULT_LANE_WIDTH_M, LaneMap
from avctl.road.path import Path, eased_offsets, easing_stations, offset_path
from avctl.road.profile import Profile
from avctl.road.scenario import KPH, Scenario, StartState
from avctl.road.traffic import Goal, RoadUser, Traffic

LOG = logging.getLogger("avctl.commonroad")

SMOOTHING_STEPS_M = (0.01, 0.03, 0.1, 0.2, 0.35, 0.5)
"""RMS distances tried, in order, between the reference path and the route's centre line [m]."""
SMOOTHING_MAX_M = SMOOTHING_STEPS_M[-1]
BEHIND_START_M = 3.0
"""The reference path starts this far behind the car's projection on the route [m]."""
JOIN_TIME_S = 3.0
"""A joining curve reaches the route no sooner than this at the initial speed [s]."""
JOIN_DISTANCE_M = 0.25
"""A car farther than this from its route's centre line first drives onto it along a joining
curve; nearer, the controller closes the offset [m]. Recorded starts lie up to a metre off the
centre line; closing that as a tracking error yaws the car 10 deg into the next lane (measured:
into a car passing there, on USA_US101)."""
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
GOAL_LEAVE_RATIO = 2.0
"""A goal off every lanelet is driven to from this many times its offset before its foot on the
route (the start's joining curve, mirrored)."""
GOAL_PAST_M = 10.0
"""The path runs on this far past such a goal's centre, along its orientation [m]."""
GOAL_ON_PATH_M = 3.5
"""A goal region whose centre lies within this of the path is on the route (a lane's width) [m]."""
ONWARD_M = 50.0
"""The route runs on along the map past its last lanelet this far, where the map goes on [m]."""
ROUTE_HEADING_MAX_RAD = math.pi / 4
"""A candidate route whose direction where the car meets it differs more runs across the car."""
ROUTE_DECEL_MPS2 = 3.0
"""A candidate route whose corners ask more braking of the initial speed than this is taken only
when every route does (a firm but ordinary stop) [m/s^2]."""
ROUTE_LATERAL_ACCEL_MPS2 = 4.0
"""Lateral acceleration at which the route choice takes the corners (a brisk driver's) [m/s^2]."""
DEFAULT_LIMIT_KPH = {"urban": 50.0, "country": 100.0, "highway": 130.0, "interstate": 130.0}
"""Speed limit of a lanelet without a MAX_SPEED sign, by its type [km/h]."""


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """commonroad-io prints and warns about old formats; keep that off the console, in the log."""
    out = io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out):
        warnings.simplefilter("always")
        yield
    for line in out.getvalue().splitlines():
        if line.strip():
            LOG.info(line)
    for w in caught:
        LOG.info("%s: %s", w.category.__name__, w.message)


def _open(path: FsPath):  # type: ignore[no-untyped-def]
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise ConfigError("CommonRoad scenario files need commonroad-io: pip install 'avctl[commonroad]'") from None
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file")
    try:
        with _quiet():
            return CommonRoadFileReader(str(path)).open()
    except Exception as exc:  # noqa: BLE001 - the reader raises many kinds for a bad file
        raise ScenarioError(f"{path}: not a readable CommonRoad file ({type(exc).__name__}: {exc})") from None


def _start_state(file: FsPath, init: Any) -> StartState:
    try:
        position = np.asarray(init.position, dtype=float).reshape(2)
        heading, speed = float(init.orientation), float(init.velocity)
    except (AttributeError, TypeError, ValueError):
        raise ScenarioError(f"{file}: the initial state needs an exact position, orientation and velocity") from None
    if not (np.all(np.isfinite(position)) and math.isfinite(heading) and math.isfinite(speed)):
        raise ScenarioError(f"{file}: the initial state has non-finite values")
    return StartState(
        float(position[0]),
        float(position[1]),
        heading,
        max(speed, 0.0),
        float(getattr(init, "yaw_rate", 0.0) or 0.0),
        float(getattr(init, "slip_angle", 0.0) or 0.0),
    )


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


def _routing_problem(network: Any, problem: Any, start: StartState, file: FsPath) -> Any:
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


def _route(network: Any, problem: Any, start: StartState, file: FsPath) -> Any:
    """The reference path object of commonroad-route-planner for the planning problem: of its
    candidates, the one :func:`_route_key` ranks first."""
    try:
        from commonroad_route_planner.reference_path_planner import ReferencePathPlanner
        from commonroad_route_planner.route_planner import RoutePlanner
    except ImportError:
        raise ConfigError("CommonRoad routes need commonroad-route-planner: pip install 'avctl[commonroad]'") from None
    try:
        with _quiet():
            routes = RoutePlanner(network, problem, logging_level=logging.CRITICAL).plan_routes()
            planner = ReferencePathPlanner(network, problem, routes, logging_level=logging.CRITICAL)
            candidates = planner.plan_all_reference_paths()[0]
    except (ValueError, KeyError, IndexError) as exc:
        raise ScenarioError(f"{file}: no route from the start to the goal ({exc})") from None
    candidates = [c for c in candidates if len(np.asarray(c.reference_path)) >= 2]
    if not candidates:
        raise ScenarioError(f"{file}: no route from the start to the goal")
    return min(candidates, key=lambda c: _route_key(c, start))


def _route_key(route: Any, start: StartState) -> tuple[bool, bool, int, float]:
    """Rank of a candidate route, best first: one that runs the car's way (heading within
    ``ROUTE_HEADING_MAX_RAD`` where the car meets it), that the car can enter from its initial
    speed braking no harder than ``ROUTE_DECEL_MPS2`` for corners taken at
    ``ROUTE_LATERAL_ACCEL_MPS2``, then the fewest lane changes, then the shortest. Without the
    second test a goal that is only a time interval picks the shortest route, even a hairpin that
    begins under a fast car."""
    xy = np.asarray(route.reference_path, dtype=float)
    length = _arc_lengths(xy)
    s_car, _ = _foot(xy, np.array([start.x_m, start.y_m]))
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


def _smoothed_path(xy: np.ndarray, turning_radius_m: float, file: FsPath) -> Path:
    """The least smoothed path through ``xy`` whose radius stays above the turning radius."""
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-3])
    xy = xy[keep]
    if len(xy) < 3:
        raise ScenarioError(f"{file}: the route's centre line has {len(xy)} distinct points (needs 3)")
    path = None
    for sigma in SMOOTHING_STEPS_M:
        try:
            path = Path(xy[:, 0], xy[:, 1], smoothing_m=sigma)
        except ScenarioError as exc:
            raise ScenarioError(f"{file}: {exc}") from None
        if not path.tighter_than(turning_radius_m):
            break
    assert path is not None
    return path


def _arc_lengths(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _foot(ref_xy: np.ndarray, xy: np.ndarray) -> tuple[float, float]:
    """(arc length of the point of the polyline nearest ``xy``, its distance) [m]."""
    seg = np.diff(ref_xy, axis=0)
    rel = xy - ref_xy[:-1]
    u = np.clip(np.einsum("ij,ij->i", rel, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
    foot = ref_xy[:-1] + u[:, None] * seg
    d = np.hypot(*(foot - xy).T)
    i = int(np.argmin(d))
    return float(_arc_lengths(ref_xy)[i] + u[i] * math.hypot(*seg[i])), float(d[i])


def _at(ref_xy: np.ndarray, length: np.ndarray, s: float) -> np.ndarray:
    return np.array([np.interp(s, length, ref_xy[:, 0]), np.interp(s, length, ref_xy[:, 1])])


def _hermite(p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Points every ~0.5 m of the cubic Hermite curve from ``p0`` to ``p1`` leaving and meeting
    the unit tangents ``t0`` and ``t1``, scaled by the chord."""
    chord = float(np.hypot(*(p1 - p0)))
    u = np.linspace(0.0, 1.0, max(10, round(chord / 0.5)))[:, None]
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * chord * t0 + h01 * p1 + h11 * chord * t1


def _to_goal(
    points: np.ndarray, s_on_route: float, start: StartState, centre: np.ndarray, heading: float | None
) -> np.ndarray | None:
    """The path's points with a last leg that leaves the route for a goal off every lanelet: a
    Hermite curve from ``GOAL_LEAVE_RATIO`` times the goal's offset before its foot on the route
    (or from the car, when that is before ``s_on_route``, where the car is on its route) to the
    goal's centre, meeting it at its orientation
    (else along the chord), then straight on past it. None when a forward drive cannot take it:
    the goal lies behind the leaving point, or faces back against the chord (a bay to reverse into,
    or a U-turn)."""
    length = _arc_lengths(points)
    s_foot, off = _foot(points, centre)
    s_leave = s_foot - GOAL_LEAVE_RATIO * off
    if s_leave > s_on_route + 1.0:
        p0 = _at(points, length, s_leave)
        t0 = _at(points, length, s_leave + 0.5) - _at(points, length, s_leave - 0.5)
        kept = points[length < s_leave - 0.25]
    else:  # straight from the car
        p0 = np.array([start.x_m, start.y_m])
        t0 = np.array([math.cos(start.psi_rad), math.sin(start.psi_rad)])
        kept = (p0 - t0 * BEHIND_START_M)[None, :]
    t0 /= max(float(np.hypot(*t0)), 1e-12)
    chord = (centre - p0) / max(float(np.hypot(*(centre - p0))), 1e-12)
    t1 = chord if heading is None else np.array([math.cos(heading), math.sin(heading)])
    if float(chord @ t0) < 0.0 or float(chord @ t1) < 0.0:
        return None
    past = centre + t1 * np.arange(0.5, GOAL_PAST_M + 0.25, 0.5)[:, None]
    return np.vstack([kept, _hermite(p0, t0, centre, t1), past])


def _turn(lanelet: Any, heading: float) -> float:
    """How far a lanelet's first 10 m turn from ``heading`` [rad]."""
    c = np.asarray(lanelet.center_vertices, dtype=float)
    ahead = c[min(len(c) - 1, int(np.searchsorted(_arc_lengths(c), 10.0)))]
    return abs(math.remainder(math.atan2(*(ahead - c[0])[::-1]) - heading, 2 * math.pi))


def _onward(network: Any, ref_xy: np.ndarray, route_ids: list[int]) -> tuple[np.ndarray, list[int]]:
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
        points.append(c[1:])
        ids.append(int(lanelet.lanelet_id))
        added += float(_arc_lengths(c)[-1])
        end, heading = c[-1], math.atan2(*(c[-1] - c[-2])[::-1])
    return np.vstack(points), ids


def _path_points(ref_xy: np.ndarray, start: StartState) -> tuple[np.ndarray, float]:
    """The reference path's points, and where along them the car is on its route [m]: the route's
    centre line from ``BEHIND_START_M`` behind the car's nearest point on it. A car more than
    ``JOIN_DISTANCE_M`` off the route first joins it: a cubic Hermite curve from the car's pose to
    the route, meeting it tangentially twice as far ahead as the car is off it, or ``JOIN_TIME_S``
    of its initial speed ahead, at least 10 m."""
    xy = np.array([start.x_m, start.y_m])
    length = _arc_lengths(ref_xy)
    s_car, off = _foot(ref_xy, xy)
    if off > JOIN_DISTANCE_M:
        s_join = min(s_car + max(2.0 * off, 10.0, JOIN_TIME_S * start.speed_mps), length[-1])
        p1 = _at(ref_xy, length, s_join)
        t1 = _at(ref_xy, length, min(s_join + 0.5, length[-1])) - _at(ref_xy, length, s_join - 0.5)
        t1 /= max(np.hypot(*t1), 1e-12)
        t0 = np.array([math.cos(start.psi_rad), math.sin(start.psi_rad)])
        LOG.info("the car starts %.1f m off its route: a curve joins it", off)
        joint = np.vstack([xy - t0 * BEHIND_START_M, _hermite(xy, t0, p1, t1)])
        return np.vstack([joint, ref_xy[length > s_join + 0.25]]), float(_arc_lengths(joint)[-1])
    s0 = s_car - BEHIND_START_M
    if s0 < 0.0:  # the route begins ahead of the car: extend it back along its first direction
        d = (ref_xy[1] - ref_xy[0]) / max(math.hypot(*(ref_xy[1] - ref_xy[0])), 1e-12)
        return np.vstack([ref_xy[0] + d * s0, ref_xy]), BEHIND_START_M
    return np.vstack([_at(ref_xy, length, s0), ref_xy[length > s0]]), BEHIND_START_M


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


LANE_STEP_M = 1.0
"""Station spacing of a file's lane map [m]."""
NEIGHBOURS_MAX = 3
"""Same-direction neighbours walked on each side of a route lanelet."""


def _offsets(path: Path, vertices: np.ndarray, s_guess: float, window_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(stations, signed offsets) of polyline ``vertices`` on ``path``, sorted by station, searched
    within ``window_m`` of ``s_guess``."""
    s, d = np.empty(len(vertices)), np.empty(len(vertices))
    for i, (x, y) in enumerate(vertices):
        p = path.project(float(x), float(y), s_guess=s_guess, back_m=window_m, ahead_m=window_m)
        s[i], d[i] = p.s_m, p.lateral_error_m
    order = np.argsort(s)
    return s[order], d[order]


NO_CROSSING = frozenset({"solid", "solid_solid", "broad_solid", "solid_dashed", "dashed_solid", "curb",
                         "lowered_curb"})  # fmt: skip
"""Line markings that no lane change crosses (a double line with a dashed side among them: which side
is which, the format leaves to the file)."""


def _crossable(a: Any, side: str, b: Any) -> bool:
    """Whether the line between lanelet ``a`` and ``b``, its neighbour on ``side`` that runs the
    other way, may be crossed: neither's marking of it is a solid line (``NO_CROSSING``); none given
    allows it. (``b`` runs the other way: the line is its boundary on the same side, by name.)"""
    marks = (getattr(a, f"line_marking_{side}_vertices", None), getattr(b, f"line_marking_{side}_vertices", None))
    return not any(getattr(m, "value", None) in NO_CROSSING for m in marks)


def _neighbours(network: Any, lanelet: Any, side: str) -> list[tuple[Any, bool]]:
    """The lanelets beside ``lanelet`` on ``side`` ("left" or "right"), nearest first: those that
    run its way, then the first that runs the other way (an oncoming lane), where the line to it
    may be crossed (:func:`_crossable`); each with whether it is oncoming."""
    out: list[tuple[Any, bool]] = []
    current = lanelet
    for _ in range(NEIGHBOURS_MAX):
        nxt = getattr(current, f"adj_{side}")
        if nxt is None:
            break
        same = bool(getattr(current, f"adj_{side}_same_direction"))
        found = network.find_lanelet_by_id(nxt)
        if found is None or found is lanelet or any(found is n for n, _ in out):
            break
        if not same:
            if _crossable(current, side, found):
                out.append((found, True))
            break
        out.append((found, False))
        current = found
    return out


def _lane_map(network: Any, route_ids: list[int], path: Path, eased: tuple[np.ndarray, np.ndarray] | None = None
              ) -> LaneMap:  # fmt: skip
    """The file's lanes along ``path`` (:class:`~avctl.road.lanes.LaneMap`): at each station the
    route's lanelet that runs under the path, its neighbours that run the same way and beyond them
    the first that runs the other way where the line to it may be crossed (:func:`_neighbours`:
    their centres and outer boundaries, projected on the path), the corridor never narrower than a lane around
    the path itself (a start that joins the route, a goal off the lanelets). ``eased``: (stations,
    offsets) by which ``path`` leaves its lanelets' centre line (:func:`_eased`): the own lane's
    centre is the path there, the line the car drives in it."""
    stations = np.arange(0.0, path.length_m + LANE_STEP_M, LANE_STEP_M)
    half = 0.5 * DEFAULT_LANE_WIDTH_M
    geometry: dict[int, Any] = {}

    def lanelet_offsets(lanelet: Any, s_guess: float, window: float, oncoming: bool = False) -> Any:
        """(centre, left boundary, right boundary, oncoming) as seen from the path: an oncoming
        lanelet's left boundary is its own right one."""
        if lanelet.lanelet_id not in geometry:
            bounds = (lanelet.right_vertices, lanelet.left_vertices) if oncoming else (
                lanelet.left_vertices, lanelet.right_vertices)  # fmt: skip
            geometry[lanelet.lanelet_id] = (
                *(_offsets(path, np.asarray(v, dtype=float), s_guess, window) for v in (lanelet.center_vertices,
                                                                                        *bounds)),
                oncoming,
            )  # fmt: skip
        return geometry[lanelet.lanelet_id]

    Offsets = tuple[Any, ...]  # centre, left and right boundaries, oncoming
    routes: list[tuple[Offsets, list[Offsets], list[Offsets]]] = []
    s_guess = 0.0
    for lid in route_ids:
        lanelet = network.find_lanelet_by_id(lid)
        if lanelet is None:
            continue
        first = np.asarray(lanelet.center_vertices, dtype=float)
        length = float(np.sum(np.hypot(*np.diff(first, axis=0).T)))
        start = path.project(
            float(first[0, 0]), float(first[0, 1]), s_guess=s_guess, back_m=20.0, ahead_m=length + 50.0
        )
        window, mid = length + 20.0, start.s_m + 0.5 * length
        lefts = [lanelet_offsets(n, mid, window, opp) for n, opp in _neighbours(network, lanelet, "left")]
        rights = [lanelet_offsets(n, mid, window, opp) for n, opp in _neighbours(network, lanelet, "right")]
        routes.append((lanelet_offsets(lanelet, mid, window), lefts, rights))
        s_guess = start.s_m + length
    n_right = max((len(r[2]) for r in routes), default=0)
    n_left = max((len(r[1]) for r in routes), default=0)
    centres = np.full((n_right + 1 + n_left, stations.size), np.nan)
    oncoming = np.zeros(centres.shape, dtype=bool)
    left, right = np.full(stations.size, half), np.full(stations.size, -half)
    own_left, own_right = np.full(stations.size, np.nan), np.full(stations.size, np.nan)  # NaN: off the lanelets
    centres[n_right] = 0.0
    for j, s in enumerate(stations):
        best: tuple[float, Offsets, list[Offsets], list[Offsets]] | None = None
        for own, lefts, rights in routes:
            cs, cd = own[0]
            if cs[0] - 0.5 <= s <= cs[-1] + 0.5:
                d = abs(float(np.interp(s, cs, cd)))
                if best is None or d < best[0]:
                    best = (d, own, lefts, rights)
        if best is None:
            continue
        _, own, lefts, rights = best
        (cs, cd), (ls, ld), (rs, rd), _ = own
        centre = float(np.interp(s, cs, cd))
        if abs(centre) > half:  # the path leaves its lanelets (for a goal beside them): the path is the lane
            continue
        centres[n_right, j] = centre
        own_left[j], own_right[j] = float(np.interp(s, ls, ld)), float(np.interp(s, rs, rd))
        left[j], right[j] = max(own_left[j], half), min(own_right[j], -half)
        for sign, chain in ((1, lefts), (-1, rights)):
            for k, (centre, lb, rb, opposite) in enumerate(chain):
                ns, nd = centre
                if not ns[0] - 0.5 <= s <= ns[-1] + 0.5:
                    break
                centres[n_right + sign * (k + 1), j] = float(np.interp(s, ns, nd))
                oncoming[n_right + sign * (k + 1), j] = opposite
                if sign > 0:
                    left[j] = max(left[j], float(np.interp(s, *lb)))
                else:
                    right[j] = min(right[j], float(np.interp(s, *rb)))
    if eased is not None:
        centres[n_right] += np.interp(stations, *eased)
    return LaneMap(stations, left, right, centres, n_right, own_left, own_right, oncoming)


EASE_MARGIN_M = 0.3
"""An eased line keeps the car's side this far inside its lane's boundaries [m] (and its front
corners, which a turn swings out by ``l^2 / 2R``)."""


def _eased(path: Path, lanes: LaneMap, half_width_m: float, front_m: float) -> tuple[Path, np.ndarray, np.ndarray]:
    """The path eased within its own lane (:func:`avctl.road.path.eased_offsets`): (the eased path,
    its stations, its offsets from ``path`` there). Held on the path where the lane leaves the car
    no room, and over the first and last ``EASE_HELD_M`` (the start, the road's end)."""
    s = lanes.s_m
    grid = easing_stations(path)
    kappa = np.abs(np.asarray(path.curvature_at(grid)))
    swing = 0.5 * kappa * front_m**2
    own_l = np.interp(grid, s, lanes.own_left_m if lanes.own_left_m is not None else lanes.left_m)
    own_r = np.interp(grid, s, lanes.own_right_m if lanes.own_right_m is not None else lanes.right_m)
    # Off the lanelets (a start that joins the route, a goal beside it): held on the path.
    room_l = np.nan_to_num(own_l - half_width_m - EASE_MARGIN_M - swing, nan=0.0)
    room_r = np.nan_to_num(-own_r - half_width_m - EASE_MARGIN_M - swing, nan=0.0)
    ends = (grid < EASE_HELD_M) | (grid > path.length_m - EASE_HELD_M)
    room_l[ends], room_r[ends] = 0.0, 0.0
    d = eased_offsets(path, grid, room_l, room_r)
    if np.max(np.abs(d), initial=0.0) < 0.01:
        return path, grid, np.zeros_like(grid)
    eased = offset_path(path, grid, d)
    x, y = eased.points  # each station's offset, at the eased path's own arc length there
    return eased, _arc_lengths(np.column_stack([x, y])), d


EASE_HELD_M = 8.0
"""The eased line keeps to the path over its first and last this many metres [m]."""


def solution_state(
    k: int, x: float, y: float, psi: float, v: float, steering_rad: float = 0.0, yaw_rate: float = 0.0,
    slip: float = 0.0, model: str = "ST",
) -> Any:  # fmt: skip
    """The car's state at the scenario's time step ``k`` as the solution writes it and the goal
    judges it: by default a state of CommonRoad's single-track model (ST, the dynamic bicycle: its
    reference point the centre of gravity), position [m], heading [rad], speed [m/s], road-wheel
    angle [rad], yaw rate [rad/s] and side slip [rad]; with ``model="KS"`` one of the kinematic
    model (position, heading, speed and ``steering_rad``, at the same reference point, CommonRoad's
    convention for every model). A dynamic car's states are not those of the kinematic model: its
    side slip and a start's yaw rate and slip angle have no kinematic explanation, and CommonRoad's
    checker may find them infeasible by more than its 2 cm."""
    from commonroad.scenario.state import KSState, STState

    if model == "KS":
        return KSState(position=np.array([x, y]), steering_angle=steering_rad, velocity=v, orientation=psi,
                       time_step=int(k))  # fmt: skip
    return STState(
        position=np.array([x, y]), steering_angle=steering_rad, velocity=v, orientation=psi, yaw_rate=yaw_rate,
        slip_angle=slip, time_step=int(k),
    )  # fmt: skip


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


def _goal(goal_region: Any, dt: float, step0: int) -> Goal:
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


def _region_span_s(goal_region: Any, path: Path, step_m: float = 0.5) -> tuple[float | None, float | None]:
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


def _off_the_road(network: Any, points: np.ndarray, centre: tuple[float, float]) -> bool:
    """Whether a goal centre lies on no lanelet and farther than ``GOAL_ON_PATH_M`` from the path."""
    if network.find_lanelet_by_position([np.asarray(centre, dtype=float)])[0]:
        return False
    return _foot(points, np.asarray(centre, dtype=float))[1] > GOAL_ON_PATH_M


def _goal_heading(goal_region: Any) -> float | None:
    """The middle of the goal's orientation interval, if it gives one [rad]."""
    for st in goal_region.state_list:
        if getattr(st, "orientation", None) is not None:
            return _exact(st.orientation)
    return None


def _exact(value: Any, default: float = 0.0) -> float:
    """A state attribute as a number: an interval's middle, or ``default`` when absent."""
    if value is None:
        return default
    if hasattr(value, "start") and hasattr(value, "end"):
        return 0.5 * (float(value.start) + float(value.end))
    return float(value)


def _xy(position: Any) -> tuple[float, float]:
    """A state's position: the point, or the centre of an uncertain position's (first) shape."""
    shape = getattr(position, "shapes", [position])[0]
    centre = getattr(shape, "center", shape)
    return float(centre[0]), float(centre[1])


def _is_the_ego(obstacle: Any, start: StartState) -> bool:
    """An obstacle that starts where and as the planning problem's car does is the ego's own
    recording (files converted from other formats often keep it)."""
    init = obstacle.initial_state
    if _exact(getattr(init, "time_step", 0)) != 0 or getattr(init, "position", None) is None:
        return False
    x, y = _xy(init.position)
    same_heading = abs(math.remainder(_exact(getattr(init, "orientation", None)) - start.psi_rad, 2 * math.pi)) < 0.1
    return math.hypot(x - start.x_m, y - start.y_m) < 0.5 and same_heading


def recorded_states(obstacle: Any) -> list[tuple[int, tuple[float, float, float, float]]]:
    """An obstacle's states as (time step, (x, y, orientation, speed)): its initial state, then its
    trajectory's (a position given as a shape: its centre)."""
    states = [obstacle.initial_state]
    trajectory = getattr(getattr(obstacle, "prediction", None), "trajectory", None)
    if trajectory is not None:
        states += list(trajectory.state_list)
    return [
        (int(_exact(s.time_step)), (*_xy(s.position), _exact(getattr(s, "orientation", None)),
                                    _exact(getattr(s, "velocity", None))))
        for s in states
    ]  # fmt: skip


def _traffic(cr: Any, start: StartState, step0: int, others: tuple[Any, ...] = ()) -> Traffic:
    """Every dynamic and static obstacle (but the ego's own recording) and ``others`` (dynamic
    obstacles of the same file's other planning problems' solutions), with the drivability
    checker's collision test; times relative to the scenario's step ``step0``."""
    users, shapes = [], []
    for obstacle in [*cr.dynamic_obstacles, *others, *cr.static_obstacles]:
        if _is_the_ego(obstacle, start):
            LOG.info("obstacle %s starts where the car does: taken for the ego's own recording", obstacle.obstacle_id)
            continue
        shape = obstacle.obstacle_shape
        length = float(getattr(shape, "length", 2 * getattr(shape, "radius", 0.5)))
        width = float(getattr(shape, "width", 2 * getattr(shape, "radius", 0.5)))
        static = obstacle in cr.static_obstacles
        rows = recorded_states(obstacle)
        kept = rows[:1] if static else rows
        x, y, psi, v = (np.array(c) for c in zip(*(state for _, state in kept), strict=True))
        t = np.array([0.0 if static else (k - step0) * cr.dt for k, _ in kept])
        users.append(RoadUser(int(obstacle.obstacle_id), obstacle.obstacle_type.value, length, width, t, x, y, psi, v))
        shapes.append(obstacle)
    return Traffic(tuple(users), _collision_test(shapes, users, cr.dt, step0) if users else None)


_CHECKER_OBJECTS: list[list[Any]] = []


def _release_objects() -> None:
    for objects in _CHECKER_OBJECTS:
        objects.clear()
    gc.collect()


def _release_at_exit(objects: list[Any]) -> None:
    """Free the collision checker's compiled objects before the interpreter's teardown, which
    otherwise reports each one still alive on stderr (nanobind's leak report): a scenario held
    by a script's global would keep them to the end."""
    if not _CHECKER_OBJECTS:
        atexit.register(_release_objects)
    _CHECKER_OBJECTS.append(objects)


def _collision_test(obstacles: list[Any], users: list[RoadUser], dt: float, step0: int):  # type: ignore[no-untyped-def]
    """``collision(t, x, y, psi, length, width)`` with commonroad-drivability-checker, or None
    without it (the run then judges no collisions and says so)."""
    try:
        import commonroad_dc.pycrcc as pycrcc
        from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import create_collision_object
    except ImportError:
        LOG.warning("commonroad-drivability-checker is not installed: collisions are not judged")
        return None
    objects = [create_collision_object(o) for o in obstacles]
    _release_at_exit(objects)
    # The broad phase: the box each obstacle's occupancies stay in over all time, and the steps it
    # is there; only those whose box the car's circle reaches are asked (the loop asks every step,
    # of tens of parked cars).
    reach = np.array([_reach_m(o) for o in obstacles])
    box = np.array([[np.min(u.x_m), np.max(u.x_m), np.min(u.y_m), np.max(u.y_m)] for u in users]).reshape(-1, 4)
    box += reach[:, None] * [-1.0, 1.0, -1.0, 1.0]
    box[~np.isfinite(box).all(axis=1)] = [-math.inf, math.inf, -math.inf, math.inf]  # unknown: always asked
    timed = np.array([hasattr(o, "obstacle_at_time") for o in objects], dtype=bool)  # time-variant
    steps = np.array(
        [[o.time_start_idx(), o.time_end_idx()] if is_timed else [-(2**62), 2**62]
         for o, is_timed in zip(objects, timed, strict=True)],
        dtype=np.int64,
    ).reshape(-1, 2)  # fmt: skip
    # ... and, for those with a state at each scenario step (and the reach of their shape), the
    # circle around that step's state: a car on the same road is near by its box at every step.
    stepwise = [math.isfinite(reach[i]) and (u.t_s.size == 1 or bool(np.all(np.abs(np.diff(u.t_s) - dt) < 1e-9)))
                for i, u in enumerate(users)]  # fmt: skip
    # The static ones in one checker of their own, asked once a step (tens of parked cars beside
    # the road are near at every step); which one, only when it says there is a collision.
    statics = [pycrcc.CollisionChecker()]
    _release_at_exit(statics)
    for i in np.flatnonzero(~timed):
        statics[0].add_collision_object(objects[i])

    def collision(
        t: float, x: float, y: float, psi: float, length: float, width: float, skip: frozenset[int] = frozenset()
    ) -> RoadUser | None:
        ego = pycrcc.RectOBB(0.5 * length, 0.5 * width, psi, x, y)
        k = step0 + round(t / dt)
        r = 0.5 * math.hypot(length, width)
        near = (box[:, 0] - r <= x) & (x <= box[:, 1] + r) & (box[:, 2] - r <= y) & (y <= box[:, 3] + r)
        near &= (steps[:, 0] <= k) & (k <= steps[:, 1])
        if not (~timed & near).any() or not statics[0].collide(ego):
            near &= timed
        for i in np.flatnonzero(near):
            user = users[i]
            if user.id in skip:
                continue
            if stepwise[i]:
                at = user.state((k - step0) * dt)
                if at is None or (at[0] - x) ** 2 + (at[1] - y) ** 2 > (reach[i] + r) ** 2:
                    continue
            if collides_at(objects[i], ego, k):
                return user
        return None

    return collision


def collides_at(obj: Any, ego: Any, k: int) -> bool:
    """Whether the drivability checker's collision object ``obj`` touches ``ego`` at the
    scenario's time step ``k`` (a time-variant one only within its steps)."""
    if hasattr(obj, "obstacle_at_time"):  # a TimeVariantCollisionObject
        if not obj.time_start_idx() <= k <= obj.time_end_idx():
            return False
        obj = obj.obstacle_at_time(k)
    return bool(obj.collide(ego))


def _reach_m(obstacle: Any) -> float:
    """How far an obstacle's occupancy reaches from its state's position [m] (its shape's farthest
    point), or inf where its occupancies are not its shape at its states (a set-based prediction,
    an uncertain position, a shape of another kind)."""
    prediction = getattr(obstacle, "prediction", None)
    states = [obstacle.initial_state]
    if prediction is not None:
        if getattr(prediction, "trajectory", None) is None:
            return math.inf
        states += list(prediction.trajectory.state_list)
    if any(not isinstance(getattr(s, "position", None), np.ndarray) for s in states):
        return math.inf
    return _shape_reach(getattr(prediction, "shape", None) or obstacle.obstacle_shape)


def _shape_reach(shape: Any) -> float:
    """A shape's farthest point from its local origin [m], inf for a kind not known here."""
    kind = type(shape).__name__
    if kind == "ShapeGroup":
        return max((_shape_reach(s) for s in shape.shapes), default=math.inf)
    if kind == "Polygon":
        return float(np.max(np.hypot(*np.asarray(shape.vertices, dtype=float).T)))
    centre = float(np.hypot(*np.asarray(getattr(shape, "center", (0.0, 0.0)), dtype=float)))
    if kind == "Rectangle":
        return centre + 0.5 * math.hypot(float(shape.length), float(shape.width))
    if kind == "Circle":
        return centre + float(shape.radius)
    return math.inf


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


def _limits(network: Any, route_ids: list[int], path: Path) -> Profile | None:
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


def _reference_speed(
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


def planning_problem_ids(file: str | FsPath) -> list[int]:
    """The ids of a CommonRoad file's planning problems, in order (each is one run)."""
    _, problems = _open(FsPath(file))
    return sorted(problems.planning_problem_dict)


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
    ahead of its reference point) [m] bound the eased line within the lanes (:func:`_eased`; off
    with ``ease=False``: the route's centre line as mapped)."""
    file = FsPath(file)
    cr, problems = _open(file)
    if not problems.planning_problem_dict:
        raise ScenarioError(f"{file}: no planning problem (where does the car start?)")
    if problem_id is None:
        problem_id = min(problems.planning_problem_dict)
    if problem_id not in problems.planning_problem_dict:
        ids = ", ".join(map(str, sorted(problems.planning_problem_dict)))
        raise ScenarioError(f"{file}: no planning problem {problem_id} (it has: {ids})")
    problem = problems.planning_problem_dict[problem_id]
    start = _start_state(file, problem.initial_state)
    step0 = int(_exact(getattr(problem.initial_state, "time_step", 0)))
    network = cr.lanelet_network
    route = _route(network, _routing_problem(network, problem, start, file), start, file)
    ref_xy, route_ids = _onward(network, np.asarray(route.reference_path, dtype=float), list(route.lanelet_ids))
    goal = _goal(problem.goal, float(cr.dt), step0)
    points, s_on_route = _path_points(ref_xy, start)
    if goal.centre_xy is not None and _off_the_road(network, points, goal.centre_xy):
        heading = _goal_heading(problem.goal)
        leg = _to_goal(points, s_on_route, start, np.asarray(goal.centre_xy), heading)
        if leg is not None:
            LOG.info("the goal lies off every lanelet: the path leaves the route for it")
            points = leg
    path = _smoothed_path(points, turning_radius_m, file)
    lanes = _lane_map(network, route_ids, path)
    if ease:
        centre_line = path
        path, on, eased = _eased(path, lanes, 0.5 * car_width_m, car_front_m)
        if path is not centre_line:  # the lanes, as seen from the eased line
            lanes = _lane_map(network, route_ids, path, (on, eased))
    entry, leave = _region_span_s(problem.goal, path)
    speed, why = _reference_speed(network, route_ids, path, start, goal, speed_kph, entry)
    if goal.centre_xy is not None:
        on_path = path.project(*goal.centre_xy)
        if abs(on_path.lateral_error_m) < GOAL_ON_PATH_M:
            goal = dataclasses.replace(goal, s_m=on_path.s_m, entry_s_m=entry, exit_s_m=leave)
    v_min = max(float(np.min(speed.values)), 1.0)
    duration = 1.3 * path.length_m / v_min + 10.0
    if math.isfinite(goal.time_s[1]):
        duration = max(duration, goal.time_s[1] + 5.0)
    traffic = _traffic(cr, start, step0, others)
    several = len(problems.planning_problem_dict) > 1
    return Scenario(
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
        speed_limit_mps=_limits(network, route_ids, path),
        options_used=("speed_kph",),
        source=(cr, problems, problem.planning_problem_id),
    )


__all__ = ["load_commonroad", "planning_problem_ids", "solution_state", "LOG"]
