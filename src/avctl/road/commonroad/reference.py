"""The reference path: the route's centre line from just behind the car (joined along a tangent
curve from a start off it; left for a goal off every lanelet), smoothed to the car's turning
radius, and eased within its lanes for the declared car's slow steering (:func:`eased_path`).
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np

from avctl.errors import ScenarioError
from avctl.road.commonroad.reading import LOG
from avctl.road.lanes import LaneMap
from avctl.road.path import Path, eased_offsets, easing_stations, offset_path
from avctl.road.scenario import StartState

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
GOAL_LEAVE_RATIO = 2.0
"""A goal off every lanelet is driven to from this many times its offset before its foot on the
route (the start's joining curve, mirrored)."""
GOAL_PAST_M = 10.0
"""The path runs on this far past such a goal's centre, along its orientation [m]."""


def smoothed_path(xy: np.ndarray, turning_radius_m: float, file: FsPath) -> Path:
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


def arc_lengths(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def foot_on_polyline(ref_xy: np.ndarray, xy: np.ndarray) -> tuple[float, float]:
    """(arc length of the point of the polyline nearest ``xy``, its distance) [m]."""
    seg = np.diff(ref_xy, axis=0)
    rel = xy - ref_xy[:-1]
    u = np.clip(np.einsum("ij,ij->i", rel, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
    foot = ref_xy[:-1] + u[:, None] * seg
    d = np.hypot(*(foot - xy).T)
    i = int(np.argmin(d))
    return float(arc_lengths(ref_xy)[i] + u[i] * math.hypot(*seg[i])), float(d[i])


def _at(ref_xy: np.ndarray, length: np.ndarray, s: float) -> np.ndarray:
    return np.array([np.interp(s, length, ref_xy[:, 0]), np.interp(s, length, ref_xy[:, 1])])


def hermite_segment(p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Points every ~0.5 m of the cubic Hermite curve from ``p0`` to ``p1`` leaving and meeting
    the unit tangents ``t0`` and ``t1``, scaled by the chord."""
    chord = float(np.hypot(*(p1 - p0)))
    u = np.linspace(0.0, 1.0, max(10, round(chord / 0.5)))[:, None]
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * chord * t0 + h01 * p1 + h11 * chord * t1


def path_to_goal(
    points: np.ndarray, s_on_route: float, start: StartState, centre: np.ndarray, heading: float | None
) -> np.ndarray | None:
    """The path's points with a last leg that leaves the route for a goal off every lanelet: a
    Hermite curve from ``GOAL_LEAVE_RATIO`` times the goal's offset before its foot on the route
    (or from the car, when that is before ``s_on_route``, where the car is on its route) to the
    goal's centre, meeting it at its orientation
    (else along the chord), then straight on past it. None when a forward drive cannot take it:
    the goal lies behind the leaving point, or faces back against the chord (a bay to reverse into,
    or a U-turn)."""
    length = arc_lengths(points)
    s_foot, off = foot_on_polyline(points, centre)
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
    return np.vstack([kept, hermite_segment(p0, t0, centre, t1), past])


def path_points(ref_xy: np.ndarray, start: StartState) -> tuple[np.ndarray, float]:
    """The reference path's points, and where along them the car is on its route [m]: the route's
    centre line from ``BEHIND_START_M`` behind the car's nearest point on it. A car more than
    ``JOIN_DISTANCE_M`` off the route first joins it: a cubic Hermite curve from the car's pose to
    the route, meeting it tangentially twice as far ahead as the car is off it, or ``JOIN_TIME_S``
    of its initial speed ahead, at least 10 m."""
    xy = np.array([start.x_m, start.y_m])
    length = arc_lengths(ref_xy)
    s_car, off = foot_on_polyline(ref_xy, xy)
    if off > JOIN_DISTANCE_M:
        s_join = min(s_car + max(2.0 * off, 10.0, JOIN_TIME_S * start.speed_mps), length[-1])
        p1 = _at(ref_xy, length, s_join)
        t1 = _at(ref_xy, length, min(s_join + 0.5, length[-1])) - _at(ref_xy, length, s_join - 0.5)
        t1 /= max(np.hypot(*t1), 1e-12)
        t0 = np.array([math.cos(start.psi_rad), math.sin(start.psi_rad)])
        LOG.info("the car starts %.1f m off its route: a curve joins it", off)
        joint = np.vstack([xy - t0 * BEHIND_START_M, hermite_segment(xy, t0, p1, t1)])
        return np.vstack([joint, ref_xy[length > s_join + 0.25]]), float(arc_lengths(joint)[-1])
    s0 = s_car - BEHIND_START_M
    if s0 < 0.0:  # the route begins ahead of the car: extend it back along its first direction
        d = (ref_xy[1] - ref_xy[0]) / max(math.hypot(*(ref_xy[1] - ref_xy[0])), 1e-12)
        return np.vstack([ref_xy[0] + d * s0, ref_xy]), BEHIND_START_M
    return np.vstack([_at(ref_xy, length, s0), ref_xy[length > s0]]), BEHIND_START_M


EASE_MARGIN_M = 0.3
"""An eased line keeps the car's side this far inside its lane's boundaries [m] (and its front
corners, which a turn swings out by ``l^2 / 2R``)."""


def eased_path(path: Path, lanes: LaneMap, half_width_m: float, front_m: float) -> tuple[Path, np.ndarray, np.ndarray]:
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
    return eased, arc_lengths(np.column_stack([x, y])), d


EASE_HELD_M = 8.0
"""The eased line keeps to the path over its first and last this many metres [m]."""
