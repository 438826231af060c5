"""The lateral candidates of a plan: quintics ``d(s)`` of the offset from the route's reference
path, from the car's offset, slope and curvature to the centre of the lane it is in, of the route's
lane, or of a neighbour (``scenario.lanes``: one that runs the same way, or a two-way road's
oncoming lane where the line may be crossed), each centre and ``planning.lane_offsets_m`` beside
it, over ``planning.lateral_times_s`` at the current speed (and gentler ones at walking pace).
Offsets as functions of the station, not of time: a standing car does not move sideways. Each is
drawn as the Cartesian curve it makes (:func:`avctl.planning.profiles.lateral_geometry`), with
where it leaves the drivable corridor and its cost (the jerk, the offset from the route's lane, a
lane change, the goal region's centre).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avctl.planning.frenet.goal import BEHIND_M
from avctl.planning.frenet.setting import Limits, PlanSetting
from avctl.planning.profiles import lateral_geometry, quintic_offsets
from avctl.road.area import outside_points

SIGMA_STEP_M = 0.5
"""Station spacing of the lateral candidates' geometry [m], at least (a fast car's reach is
sampled at no more than ``SIGMA_POINTS`` stations)."""
SIGMA_POINTS = 160


WIDENED_TIMES_S = (1.0, 1.3)
"""Quicker lateral manoeuvres a widened plan samples too [s] (each at least ``WIDENED_MIN_SHARE``
of ``planning.lateral_min_m`` long) ..."""
WIDENED_MIN_SHARE = 0.6
WIDENED_OFFSETS_M = (-1.5, -1.0, 1.0, 1.5)
"""... and offsets from each lane's centre (room beside the lane, to let a road user by) [m]."""


EXIT_SLACK_POINTS = 3
"""A footprint already partly off the road's area may have this many more of its outline's points
off it on its way back (they come and go as the outline crosses the cells)."""


@njit(cache=True)
def road_exits(inside, x0, y0, cell, x, y, th, sig, front, rear, half, edge):  # type: ignore[no-untyped-def]
    """Per lateral candidate (its poses ``x``, ``y``, ``th`` at stations ``sig`` from the car), the
    first station ahead where the footprint has more of its outline off the road's area than it
    has at the car (:func:`avctl.road.area.outside_points`; no candidate is blamed for where the
    car is: a car already partly off may be so by ``EXIT_SLACK_POINTS`` more on its way back; one
    on the road, by ``edge`` points, as the raster allows: :attr:`RoadArea.edge_points`), or inf."""
    n, m = x.shape[0], x.shape[1]
    out = np.full(n, np.inf)
    here = 0
    while here < m - 1 and sig[here] < 0.0:
        here += 1
    for i in range(n):
        base = outside_points(inside, x0, y0, cell, x[i, here], y[i, here], th[i, here], front, rear, half)
        base = base + EXIT_SLACK_POINTS if base > edge else edge
        for k in range(here + 1, m):
            if outside_points(inside, x0, y0, cell, x[i, k], y[i, k], th[i, k], front, rear, half) > base:
                out[i] = sig[k]
                break
    return out


def lateral_candidates(ps: PlanSetting, lim: Limits, s0: float, d0: float, dp0: float, dpp0: float, v0: float,
                       lon: dict) -> dict:  # fmt: skip
    """The lateral candidates from (``d0``, ``dp0``, ``dpp0``) at route station ``s0``, over the
    reach of the longitudinal candidates ``lon`` (see the module doc); within the car's own limits
    (``lim.widened``) quicker ones and more offsets too (``WIDENED_TIMES_S``, ``WIDENED_OFFSETS_M``)."""
    st, car, lanes = ps.settings, ps.car, ps.lanes
    reach = float(lon["s_rel"][:, -1].max()) + car.front_m + 10.0
    dsig = max(SIGMA_STEP_M, (max(reach, 20.0) + BEHIND_M) / SIGMA_POINTS)
    sig = np.arange(-BEHIND_M, max(reach, 20.0) + dsig, dsig)
    # The shortest manoeuvre too, whatever the speed: an evasive one, driven slower.
    spans = {max(st.lateral_min_m, v0 * T) for T in st.lateral_times_s} | {st.lateral_min_m}
    offsets: tuple[float, ...] = tuple(st.lane_offsets_m)
    others: tuple[float, ...] = (0.0,)
    if lim.widened:
        shortest = WIDENED_MIN_SHARE * st.lateral_min_m
        spans |= {max(shortest, v0 * T) for T in WIDENED_TIMES_S} | {shortest}
        offsets, others = (*offsets, *WIDENED_OFFSETS_M), (0.0, *WIDENED_OFFSETS_M)
    if v0 * min(st.lateral_times_s) < st.lateral_min_m:
        # Slow, the short durations all give the shortest length: too sharp a turn out from
        # behind a parked car or a queue. Gentler ones too.
        spans |= {1.5 * st.lateral_min_m, 2.0 * st.lateral_min_m}
    lengths = sorted(spans)
    current = lanes.lane_of(s0, d0)
    targets: list[tuple[float, float, int]] = []  # (end offset, length, lane row)
    for length in lengths:
        s_end = s0 + length
        present = dict(lanes.lanes_at(s_end))
        for row in sorted({0, current - 1, current, current + 1} & set(present)):
            # Offsets within the lane it is in (room beside a parked car); another's centre.
            for off in offsets if row == current else others:
                targets.append((present[row] + off, length, row))
    targets.append((d0, lengths[0], current))  # hold the offset (the braking fallback's)
    dT = np.array([x[0] for x in targets])
    L = np.array([x[1] for x in targets])
    rows = np.array([x[2] for x in targets])
    c = quintic_offsets(d0, dp0, dpp0, dT, L)
    s_abs = s0 + sig
    xr, yr = ps.path.position(s_abs)
    hr = ps.path.heading_at(s_abs)
    kr = ps.path.curvature_at(s_abs)
    dkr = np.interp(s_abs, ps.path.s, ps.dkappa_ref, left=0.0, right=0.0)
    left, right = lanes.corridor(s_abs)
    margin = st.road_margin_m
    x, y, th, kappa, factor, d, jerk2, sig_out, clear = lateral_geometry(
        c, L, sig, np.asarray(xr), np.asarray(yr), hr, kr, dkr, left, right, car.half_width_m + margin,
        car.front_m + margin, car.rear_m + margin,
    )  # fmt: skip
    if ps.road_area is not None:  # and off the road's own area, where the lanes do not say so
        area = ps.road_area
        front, rear, half = car.judged_outline_m or (car.front_m, car.rear_m, car.half_width_m)
        sig_out = np.minimum(sig_out, road_exits(area.inside, area.x0, area.y0, area.cell_m, x, y, th, sig, front,
                                                 rear, half, area.edge_points))  # fmt: skip
    kappa_ok = clear  # the lock is judged where each pair drives (joint_feasible)
    route_lane = {length: dict(lanes.lanes_at(s0 + length)).get(0, 0.0) for length in lengths}
    pref = np.array([route_lane[length] for length in L])
    cost = st.weight_lateral_jerk * jerk2
    cost += st.weight_offset * (dT - pref) ** 2 + st.weight_lane_change * (rows != 0)
    goal_offset = np.zeros(dT.size)
    if ps.goal_sd is not None and sig[0] <= ps.goal_sd[0] - s0 <= sig[-1]:
        # Through the goal region where its centre is (a goal in a lane is reached in that lane),
        # for the candidates that get there (the planner's pairs).
        q = int(round((ps.goal_sd[0] - s0 - sig[0]) / dsig))
        goal_offset = st.weight_goal_offset * (d[:, q] - ps.goal_sd[1]) ** 2
    return {
        "sig": sig, "x": x, "y": y, "th": th, "kappa": kappa, "factor": factor,
        "sig_out": sig_out, "kappa_ok": kappa_ok, "cost": cost, "rows": rows, "coeffs": c, "L": L,
        "current": current, "d": d, "s0": s0, "goal_offset": goal_offset, "dsig": dsig,
    }  # fmt: skip
