"""The choice among a plan's candidates: the cheapest collision-free (lateral, longitudinal) pair,
tested cheapest first against every road user's predicted poses over the horizon (with a car
closing from behind as much as one ahead); none free within ``planning.max_collision_checks``: of
those tested and the braking manoeuvres the car can steer, the one whose first contact comes last
(or never, without the headway), logged and named in the plan's note.
"""

from __future__ import annotations

import logging

import numpy as np

from avctl.planning.collision import first_collision
from avctl.planning.frenet.checks import candidate_poses, collision_steps, first_free
from avctl.planning.frenet.setting import HEADWAY_RAMP_S, PlanSetting
from avctl.planning.prediction import Futures

LOG = logging.getLogger("avctl.planning")

FAN = 12
"""Candidates kept for the pictures of a plan."""


def choose(ps: PlanSetting, ok: np.ndarray, cost: np.ndarray, lat: dict, lon: dict, fut: Futures, near: np.ndarray,
           compile_fallback: bool = False) -> tuple[tuple[int, int], str, list, int]:  # fmt: skip
    """The cheapest collision-free pair, or the braking pair that collides last (and why); and
    the road user the cheapest feasible pair would have touched, when it is not the one chosen
    (the one the plan gives way to; -1: none). ``compile_fallback``: compile the fallback's kernel
    too when a free pair is found (the first plan, which is not timed)."""
    st, car = ps.settings, ps.car
    # A following or stopping candidate keeps to its lane: only with lateral ends in that lane.
    rows = lon["lane_row"]
    lane_match = (rows[None, :] == -99) | (rows[None, :] == lat["rows"][:, None])
    usable = ok & lane_match & lon["ok"][None, :] & ~lon["brake"][None, :]
    order = np.argsort(np.where(usable, cost, np.inf), axis=None)
    n_ok = int(usable.sum())
    ox, oy, op, ov = fut.x_m[near], fut.y_m[near], fut.psi_rad[near], fut.v_mps[near]
    olen, owid = fut.length_m[near] + 2 * st.clearance_m, fut.width_m[near] + 2 * st.clearance_m
    sig_min = lat["sig"][0]
    checked = order[: min(n_ok, st.max_collision_checks)]
    pairs_i, pairs_j = np.divmod(checked, ok.shape[1])
    tables = (lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"])
    rank = first_free(pairs_i, pairs_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min, lat["dsig"],
                      *tables,
                      car.front_m, car.rear_m, car.half_width_m, st.headway_s, HEADWAY_RAMP_S / st.step_s,
                      ox, oy, op, ov, olen, owid)  # fmt: skip
    blocker = -1
    if rank != 0 and n_ok:  # the cheapest collides: with whom, first
        i, j = int(pairs_i[0]), int(pairs_j[0])
        x, y, h, v, _, _ = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig_min, lat["dsig"],
                                           *tables)  # fmt: skip
        n = int(lon["k_end"][j]) + 1
        steps = [first_collision(x[:n], y[:n], h[:n], v[:n], car.front_m, car.rear_m, car.half_width_m,
                                st.headway_s, HEADWAY_RAMP_S / st.step_s, ox[u:u + 1], oy[u:u + 1], op[u:u + 1],
                                ov[u:u + 1], olen[u:u + 1], owid[u:u + 1]) for u in range(near.size)]  # fmt: skip
        touched = [(k, u) for u, k in enumerate(steps) if k >= 0]
        if touched:
            blocker = int(fut.ids[near[min(touched)[1]]])
    fan = []
    for r in np.linspace(0, max(n_ok - 1, 0), min(FAN, n_ok)).astype(int) if n_ok else []:
        i, j = divmod(int(order[r]), ok.shape[1])
        poses = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig_min, lat["dsig"], *tables)
        fan.append((poses[0], poses[1]))
    if rank >= 0:
        if compile_fallback:  # the first plan, not timed, compiles the fallback's kernel too
            collision_steps(pairs_i[:0], pairs_j[:0], lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min,
                            lat["dsig"], *tables, car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov,
                            olen, owid)  # fmt: skip
        return (int(pairs_i[rank]), int(pairs_j[rank])), "", fan, blocker
    # None free: of those tested and the braking ones, the one whose first contact (without the
    # headway) comes last, or never; the cheapest of those. Braking alone is no answer to a car
    # closing from behind (measured: rear-ended braking in mid lane change).
    brakes = np.flatnonzero(lon["brake"])
    steerable = lon["steerable"]  # (lateral x braking)
    if not steerable.any():  # none: any lateral the car can steer at all, else any at all
        steerable = np.broadcast_to(lat["kappa_ok"][:, None] | ~lat["kappa_ok"].any(), steerable.shape)
    bi, k = np.nonzero(steerable)
    bj = brakes[k]
    all_i, all_j = np.concatenate([pairs_i, bi]), np.concatenate([pairs_j, bj])
    hits = collision_steps(all_i, all_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min, lat["dsig"],
                           *tables, car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov, olen,
                           owid)  # fmt: skip
    hits = np.where(hits < 0, ps.n, hits)
    pair_cost = cost[all_i, all_j]
    best = int(np.lexsort((pair_cost, -hits))[0])
    when = "never touches" if hits[best] >= ps.n else f"first touches at +{ps.t_rel[hits[best]]:.1f} s"
    tested = f"{checked.size} tested of {n_ok} feasible" if n_ok > checked.size else f"{n_ok} feasible"
    why = f"no collision-free candidate ({tested}): the latest to collide ({when} without the headway)"
    LOG.info("plan at s = %.1f m: %s", lat["s0"], why)
    return (int(all_i[best]), int(all_j[best])), why, fan, blocker
