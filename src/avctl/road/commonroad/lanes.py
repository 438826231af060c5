"""The lane map along the path (:class:`~avctl.road.lanes.LaneMap`): the route's lanelets, their
same-direction neighbours, and the oncoming lanes over lines that may be crossed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from avctl.road.lanes import DEFAULT_LANE_WIDTH_M, LaneMap
from avctl.road.path import Path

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


def build_lane_map(network: Any, route_ids: list[int], path: Path, eased: tuple[np.ndarray, np.ndarray] | None = None
              ) -> LaneMap:  # fmt: skip
    """The file's lanes along ``path`` (:class:`~avctl.road.lanes.LaneMap`): at each station the
    route's lanelet that runs under the path, its neighbours that run the same way and beyond them
    the first that runs the other way where the line to it may be crossed (:func:`_neighbours`:
    their centres and outer boundaries, projected on the path), the corridor never narrower than a lane around
    the path itself (a start that joins the route, a goal off the lanelets). ``eased``: (stations,
    offsets) by which ``path`` leaves its lanelets' centre line (:func:`eased_path`): the own lane's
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
