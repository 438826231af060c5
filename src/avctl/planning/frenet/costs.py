"""The costs of a plan's (lateral, longitudinal) pairs beyond each part's own: the gap behind the
road user ahead in a lane, a stop too close behind a static road user to steer out past it, the
terms CommonRoad's competition ranks by (TR1: the steering rate, the offset from the lane centre),
and the time over an oncoming lane (with whether the way back stays clear).
"""

from __future__ import annotations

import numpy as np

from avctl.planning.frenet.goal import COMFORT_DECEL_MPS2
from avctl.planning.frenet.setting import HEADWAY_RAMP_S, PlanSetting
from avctl.planning.prediction import Futures
from avctl.road.lanes import DEFAULT_LANE_WIDTH_M
from avctl.road.path import project_many

STOP_BLOCKED_COST = 100.0
"""The extra cost of a stop too close behind a static obstacle to steer out past it."""
ONCOMING_RETURN_S = 3.0
"""A plan that ends over an oncoming lane leaves this long, at least, before what comes the other
way there reaches it [s]: a lane change back (1.7 s at the shortest) and a margin."""


def gap_costs(ps: PlanSetting, tracks: dict[int, tuple[np.ndarray, np.ndarray]], s0: float, p: np.ndarray,
              v: np.ndarray, k_end: np.ndarray) -> dict[int, np.ndarray]:  # fmt: skip
    """Per lane row with a road user ahead (``tracks``: where it is expected, as
    :func:`~avctl.planning.frenet.longitudinal.lead_track` says), each longitudinal candidate's
    cost of falling short of the following gap behind it (``planning.weight_gap``,
    ``planning.weight_standstill``), and of its nearness (``planning.weight_obstacle_distance``),
    until the run ends at the goal (``k_end``)."""
    st = ps.settings
    weigh_in = np.minimum(ps.t_rel / HEADWAY_RAMP_S, 1.0)[None, :] * st.step_s
    weigh_in = np.where(np.arange(ps.n)[None, :] <= k_end[:, None], weigh_in, 0.0)
    until = np.where(np.arange(ps.n)[None, :] <= k_end[:, None], st.step_s, 0.0)
    costs = {}
    for row, (behind, _) in tracks.items():
        gap = (behind - s0)[None, :] - p
        short_time = np.maximum(ps.standstill_m + ps.time_gap_s * v - gap, 0.0)
        short_stand = np.maximum(ps.standstill_m - gap, 0.0)
        shortfall = st.weight_gap * short_time**2 + st.weight_standstill * short_stand**2
        # TR1's distance to the road user ahead in the lane, exp(-0.2 d) (its D term).
        near = st.weight_obstacle_distance * np.exp(-0.2 * np.maximum(gap, 0.0))
        costs[row] = np.sum(shortfall * weigh_in + near * until, axis=1)
    return costs


def blocked_cost(ps: PlanSetting, lat: dict, lon: dict) -> np.ndarray:
    """``STOP_BLOCKED_COST`` for the pairs that come to stand (where they end, or braking on
    from there at the comfort deceleration) behind a static road user in its lane, too close to
    steer out past it (nearer than ``follow.standstill_m`` and ``planning.pass_room_m``): a
    myopic planner would otherwise stop where it cannot go on (measured: waiting for an
    oncoming car, it crept up to 0.4 m behind a parked car and stood there)."""
    cost = np.zeros((lat["d"].shape[0], lon["s_rel"].shape[0]))
    if not lon["blocking"]:
        return cost
    end = lon["s_rel"][:, -1]
    stands_at = end + lon["sd"][:, -1] ** 2 / (2.0 * COMFORT_DECEL_MPS2) + lat["s0"]
    q = np.clip((end - lat["sig"][0]) / lat["dsig"], 0, lat["d"].shape[1] - 1).astype(int)
    d_end = lat["d"][:, q]  # (lateral x longitudinal)
    room = ps.standstill_m + ps.settings.pass_room_m - 0.5  # the stop with room to pass is clear of it
    for s_rear, d_lead in lon["blocking"]:  # (s_rear: where the car's front would touch it)
        behind = (stands_at > s_rear - room) & (stands_at < s_rear + 1.0)
        in_lane = np.abs(d_end - d_lead) < 0.5 * DEFAULT_LANE_WIDTH_M
        cost += np.where(behind[None, :] & in_lane, STOP_BLOCKED_COST, 0.0)
    return cost


def ranked_terms(ps: PlanSetting, s0: float, lat: dict, lon: dict) -> np.ndarray:
    """Per pair, the terms of the cost CommonRoad's competition ranks by (TR1) that depend on
    the lateral and the longitudinal candidate together, until the run ends at the goal: the
    steering rate, ``int (l dkappa/dt)^2 dt`` (the kinematic steering of the curvature's rate,
    ``planning.weight_steer_rate``), and the offset from the nearest lane centre, ``int d^2 dt``
    (``planning.weight_lane_centre``). Along the lateral candidate's stations, as integrals over
    its route distance (``dt = ds / v``, ``dkappa/dt = v dkappa/ds``) at the longitudinal
    candidate's mean speed: a table each, read where the run ends."""
    st, lanes, car = ps.settings, ps.lanes, ps.car
    sig, dsig = lat["sig"], lat["dsig"]
    ahead = sig >= 0.0
    dk = np.diff(lat["kappa"], axis=1, append=lat["kappa"][:, -1:]) / dsig
    col = np.clip(np.floor((s0 + sig) / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
    centres = lanes.centres_m[:, col]  # (lanes x stations)
    off = np.nanmin(np.abs(lat["d"][:, None, :] - centres[None]), axis=1, initial=np.inf)
    off = np.where(np.isfinite(off), off, 0.0)
    rate = np.cumsum(np.where(ahead, dk**2, 0.0), axis=1) * dsig  # int dkappa/ds^2 ds (lat x stations)
    offset = np.cumsum(np.where(ahead, off**2, 0.0), axis=1) * dsig  # int d^2 ds
    k_end = lon["k_end"]
    end = lon["s_rel"][np.arange(k_end.size), k_end]
    q = np.clip(np.round((end - sig[0]) / dsig).astype(int), 0, sig.size - 1)
    steps = np.arange(ps.n)[None, :] <= k_end[:, None]
    v_mean = np.maximum(np.sum(lon["sd"] * steps, axis=1) / np.sum(steps, axis=1), 0.5)
    steer = st.weight_steer_rate * car.wheelbase_m**2 * rate[:, q] * v_mean[None, :]
    return steer + st.weight_lane_centre * offset[:, q] / v_mean[None, :]


def oncoming(ps: PlanSetting, s0: float, lat: dict, lon: dict, fut: Futures, near: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Passing over an oncoming lane, per pair: the cost of the time its footprint spends over
    the line (``planning.weight_oncoming_s``, until the run ends), and whether a pair that ends
    the horizon in the oncoming lane leaves ``ONCOMING_RETURN_S`` before what comes the other
    way there reaches it (the time to be back in its own lane): the next plans must find the
    way back clear."""
    st, car, lanes = ps.settings, ps.car, ps.lanes
    p = s0 + lon["s_rel"]  # (lon x steps) route stations
    col = np.clip(np.floor(p / (lanes.s_m[1] - lanes.s_m[0])).astype(int), 0, lanes.s_m.size - 1)
    q = np.clip(np.round((lon["s_rel"] - lat["sig"][0]) / lat["dsig"]).astype(int), 0, lat["d"].shape[1] - 1)
    d = lat["d"][:, q]  # (lat x lon x steps) offsets
    half = car.half_width_m
    left_line, right_line = (line[col][None] for line in ps.oncoming_lines)  # NaN: none there
    with np.errstate(invalid="ignore"):
        over = (d + half > left_line) | (d - half < right_line)
    until = np.arange(ps.n)[None, :] <= lon["k_end"][:, None]  # what happens after the end does not count
    cost = st.weight_oncoming_s * st.step_s * np.sum(over & until[None], axis=2)
    # Over there at the step the run would end at the goal, it is not in the goal's lane: the
    # run goes on (and what follows was never tested).
    at_goal = lon["k_end"] < ps.n - 1
    ok = ~(over[:, np.arange(lon["k_end"].size), lon["k_end"]] & at_goal[None, :])
    # Ending the horizon over there (and the run goes on): what comes the other way keeps away.
    ends_over = over[:, :, -1] & ~at_goal[None, :]
    if not ends_over.any() or not near.size:
        return cost, ok
    last = np.isfinite(fut.x_m[near, -1])
    users = near[last]
    if not users.size:
        return cost, ok
    s_u, d_u, h_u = project_many(ps.path, fut.x_m[users, -1], fut.y_m[users, -1], s0, 5.0, 400.0)
    toward = np.cos(fut.psi_rad[users, -1] - h_u) < -0.5  # coming the other way
    v_u = np.maximum(np.nan_to_num(fut.v_mps[users, -1]), 0.0)
    s_end = p[:, -1]  # (lon,)
    v_end = lon["sd"][:, -1]
    gap = s_u[None, :] - s_end[:, None] - car.front_m - 0.5 * fut.length_m[users][None, :]
    meets = toward[None, :] & (gap > -car.rear_m)
    t_meet = np.where(meets, np.maximum(gap, 0.0) / np.maximum(v_end[:, None] + v_u[None, :], 0.1), np.inf)
    # A road user that comes the other way in the lane the pair ends in (within a lane's width).
    d_end = d[:, :, -1]  # (lat x lon)
    same_lane = np.abs(d_end[:, :, None] - d_u[None, None, :]) < DEFAULT_LANE_WIDTH_M
    soon = same_lane & (t_meet[None, :, :] < ONCOMING_RETURN_S)
    return cost, ok & ~(ends_over & soon.any(axis=2))
