"""The choice among a plan's candidates: the cheapest collision-free (lateral, longitudinal) pair
of a pass (:func:`cheapest_free`), tested cheapest first against every road user's predicted
poses over the horizon (with a car closing from behind as much as one ahead); none free in any
pass within ``planning.max_collision_checks``: the least bad (:func:`least_bad`) of those tested
and the braking manoeuvres the car can steer, the one whose first contact comes last (or never,
without the headway), at the smallest closing speed, logged and named in the plan's note.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from avctl.planning.collision import first_collision
from avctl.planning.frenet.checks import candidate_poses, collision_steps, first_free
from avctl.planning.frenet.setting import HEADWAY_RAMP_S, Limits, PlanSetting
from avctl.planning.prediction import Futures

LOG = logging.getLogger("avctl.planning")

FAN = 12
"""Candidates kept for the pictures of a plan."""
LATEST_KEPT = 24
"""The fallback weighs the closing speed of this many of the latest to collide, at most."""


@dataclass
class Weighed:
    """One pass's candidates (within its limits ``lim``) and what :func:`cheapest_free` found."""

    lim: Limits
    lat: dict
    lon: dict
    ok: np.ndarray
    """Which pairs the car can drive (lateral x longitudinal)."""
    cost: np.ndarray
    chosen: tuple[int, int] | None
    """The cheapest collision-free pair, or None."""
    fan: list
    blocker: int
    """The road user the cheapest feasible pair would have touched, when it is not the one chosen
    (the one the plan gives way to; -1: none)."""
    tested: tuple[np.ndarray, np.ndarray]
    """The pairs tested and found to collide, cheapest first (lateral, longitudinal indices)."""
    feasible: int
    """How many pairs were feasible, and usable."""

    @property
    def misses_window(self) -> bool:
        """The pair chosen arrives outside the goal's time window (as its cost estimates it)."""
        return self.chosen is not None and bool(self.lon["misses"][self.chosen[1]])


LATE = 1e9
"""Added to a pair's cost to order it after every pair on time (the goal's window decides)."""


def usable_order(ok: np.ndarray, cost: np.ndarray, lat: dict, lon: dict, on_time_first: bool = False
                 ) -> tuple[np.ndarray, int]:  # fmt: skip
    """The pairs that may be chosen, cheapest first (flat indices; ``on_time_first``: those that
    arrive inside the goal's time window before those that miss it), and how many there are: a
    following or stopping candidate keeps to its lane (only with lateral ends in that lane), the
    braking fallback is none."""
    rows = lon["lane_row"]
    lane_match = (rows[None, :] == -99) | (rows[None, :] == lat["rows"][:, None])
    usable = ok & lane_match & lon["ok"][None, :] & ~lon["brake"][None, :]
    if on_time_first:
        cost = cost + LATE * lon["misses"][None, :]
    return np.argsort(np.where(usable, cost, np.inf), axis=None), int(usable.sum())


Users = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""The near road users for the collision test: x, y, heading, speed, length, width (grown)."""


def _users(fut: Futures, near: np.ndarray, clearance: float) -> Users:
    """The near road users' poses, speeds and footprints grown by ``clearance`` on each side."""
    return (fut.x_m[near], fut.y_m[near], fut.psi_rad[near], fut.v_mps[near], fut.length_m[near] + 2 * clearance,
            fut.width_m[near] + 2 * clearance)  # fmt: skip


def _tables(lat: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"]


def cheapest_free(ps: PlanSetting, lim: Limits, ok: np.ndarray, cost: np.ndarray, lat: dict, lon: dict, fut: Futures,
                  near: np.ndarray, compile_fallback: bool = False,
                  on_time_first: bool = False) -> Weighed:  # fmt: skip
    """The cheapest collision-free pair of one pass within ``lim`` (its headway and clearance;
    ``on_time_first``: the cheapest of those inside the goal's time window, where one is free),
    the fan for the pictures, the road user the cheapest would have touched, and the pairs tested.
    ``compile_fallback``: compile the fallback's kernel too when a free pair is found (the first
    plan, which is not timed)."""
    st, car = ps.settings, ps.car
    order, n_ok = usable_order(ok, cost, lat, lon, on_time_first)
    users = _users(fut, near, lim.clearance_m)
    sig_min, tables = lat["sig"][0], _tables(lat)
    checked = order[: min(n_ok, st.max_collision_checks)]
    pairs_i, pairs_j = np.divmod(checked, ok.shape[1])
    ramp = HEADWAY_RAMP_S / st.step_s
    ox, oy, op, ov, olen, owid = users
    rank = first_free(pairs_i, pairs_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], sig_min, lat["dsig"],
                      *tables, car.front_m, car.rear_m, car.half_width_m, lim.headway_s, ramp, ox, oy, op, ov, olen,
                      owid)  # fmt: skip
    blocker = -1
    if rank != 0 and n_ok:  # the cheapest collides: with whom, first
        i, j = int(pairs_i[0]), int(pairs_j[0])
        x, y, h, v, _, _ = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], sig_min, lat["dsig"],
                                           *tables)  # fmt: skip
        n = int(lon["k_end"][j]) + 1
        steps = [first_collision(x[:n], y[:n], h[:n], v[:n], car.front_m, car.rear_m, car.half_width_m,
                                 lim.headway_s, ramp, ox[q:q + 1], oy[q:q + 1], op[q:q + 1], ov[q:q + 1],
                                 olen[q:q + 1], owid[q:q + 1]) for q in range(near.size)]  # fmt: skip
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
                            lat["dsig"], *tables, car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov, olen,
                            owid, 0.0, 1.0)  # fmt: skip
        chosen: tuple[int, int] | None = (int(pairs_i[rank]), int(pairs_j[rank]))
        tested = (pairs_i[:rank], pairs_j[:rank])
    else:
        chosen, tested = None, (pairs_i, pairs_j)
    return Weighed(lim, lat, lon, ok, cost, chosen, fan, blocker, tested, n_ok)


def least_bad(
    ps: PlanSetting, passes: list[Weighed], fut: Futures, near: np.ndarray, others: tuple[bool, ...] = ()
) -> tuple[int, tuple[int, int], str]:
    """None free in any pass: of the pairs tested and the braking ones the car can steer and that
    stay on the road (none such: those that leave it last; measured: a car beside the road's edge
    after a swerve drove off it along any lateral), in every pass, the one that runs into a road
    user ahead of it last, or never (ours at fault is the worst outcome: measured, a car creeping
    into a stopped car ahead to delay one predicted from behind); of those, the one whose first
    contact with anyone (without the headway, at the smallest clearance) comes last, or never; of
    those as late, the one that meets the road user at the smallest closing speed; then one along
    the route the car is on (``others``: which passes take another); then the cheapest. Braking
    alone is no answer to a car closing from behind (measured: rear-ended braking in mid lane
    change). (pass, pair, why)."""
    clearance = min(w.lim.clearance_m for w in passes)
    users = _users(fut, near, clearance)
    ahead, headway = _ahead(passes[0], users), passes[0].lim.headway_s
    found = []  # (contact ahead, first contact step, closing speed, another route, cost, pass, i, j)
    for p, w in enumerate(passes):
        lat, lon = w.lat, w.lon
        brakes = np.flatnonzero(lon["brake"])
        steerable = lon["steerable"]  # (lateral x braking)
        if not steerable.any():  # none: of the laterals the car can steer at all (else any), those off the road last
            rows = lat["kappa_ok"] | ~lat["kappa_ok"].any()
            rows &= lat["sig_out"] >= lat["sig_out"][rows].max()
            steerable = np.broadcast_to(rows[:, None], steerable.shape)
        bi, k = np.nonzero(steerable)
        all_i, all_j = np.concatenate([w.tested[0], bi]), np.concatenate([w.tested[1], brakes[k]])
        # Into a road user ahead judged with the headway too (one that only just clears a car
        # braking ahead is not clear of it); the first contact with anyone, without.
        into = _first_contacts(ps, w, all_i, all_j, users, ahead, headway)
        hits = np.minimum(_first_contacts(ps, w, all_i, all_j, users, ahead, 0.0),
                          _first_contacts(ps, w, all_i, all_j, users, ~ahead, 0.0))  # fmt: skip
        latest = np.lexsort((w.cost[all_i, all_j], -hits, -into))[:LATEST_KEPT]
        for r in latest:
            i, j = int(all_i[r]), int(all_j[r])
            speed = _closing_speed(ps, w, i, j, int(hits[r]), users) if hits[r] < ps.n else 0.0
            other = bool(others[p]) if others else False
            found.append((-int(into[r]), -int(hits[r]), speed, other, float(w.cost[i, j]), p, i, j))
    _, step, speed, _, _, p, i, j = min(found)
    when = "never touches" if -step >= ps.n else f"first touches at +{ps.t_rel[-step]:.1f} s, {speed:.1f} m/s closing"
    tested = sum(w.feasible for w in passes)
    checked = sum(len(w.tested[0]) for w in passes)
    counted = f"{checked} tested of {tested} feasible" if tested > checked else f"{tested} feasible"
    widened = " (the car's own limits too)" if len(passes) > 1 else ""
    why = f"no collision-free candidate{widened} ({counted}): the least bad ({when} without the headway)"
    LOG.info("plan at s = %.1f m: %s", passes[0].lat["s0"], why)
    return p, (i, j), why


def _first_contacts(ps: PlanSetting, w: Weighed, pairs_i: np.ndarray, pairs_j: np.ndarray, users: Users,
                    which: np.ndarray, headway_s: float) -> np.ndarray:  # fmt: skip
    """Each pair's first step touching one of the road users ``which`` within ``headway_s`` (else ``ps.n``)."""
    lat, lon, car = w.lat, w.lon, ps.car
    ox, oy, op, ov, olen, owid = (u[which] for u in users)
    k = collision_steps(pairs_i, pairs_j, lon["s_rel"], lon["sd"], lon["sdd"], lon["k_end"], lat["sig"][0], lat["dsig"],
                        *_tables(lat), car.front_m, car.rear_m, car.half_width_m, ox, oy, op, ov, olen, owid, headway_s,
                        HEADWAY_RAMP_S / ps.settings.step_s)  # fmt: skip
    return np.where(k < 0, ps.n, k)


def _ahead(w: Weighed, users: Users) -> np.ndarray:
    """Which road users are ahead of the car now, within 45 deg of its heading (running into one
    of those is the car's fault: :func:`avctl.sim.loop._collision`'s test)."""
    lat, lon = w.lat, w.lon
    x, y, h, _, _, _ = candidate_poses(0, lon["s_rel"][0], lon["sd"][0], lon["sdd"][0], lat["sig"][0], lat["dsig"],
                                       *_tables(lat))  # fmt: skip
    ox, oy = users[0][:, 0], users[1][:, 0]
    c, s = math.cos(h[0]), math.sin(h[0])
    along, across = (ox - x[0]) * c + (oy - y[0]) * s, -(ox - x[0]) * s + (oy - y[0]) * c
    return np.isfinite(along) & (along > 0.0) & (np.abs(across) < along)


def _closing_speed(ps: PlanSetting, w: Weighed, i: int, j: int, k: int, users: Users) -> float:
    """How fast pair (``i``, ``j``) of pass ``w`` and the road user it first touches at step ``k``
    close on each other there [m/s] (the relative velocity's size)."""
    lat, lon, car = w.lat, w.lon, ps.car
    x, y, h, v, _, _ = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], lat["sig"][0], lat["dsig"],
                                       *_tables(lat))  # fmt: skip
    ox, oy, op, ov, olen, owid = users
    worst = 0.0
    for u in range(ox.shape[0]):
        if first_collision(x[: k + 1], y[: k + 1], h[: k + 1], v[: k + 1], car.front_m, car.rear_m, car.half_width_m,
                           0.0, 1.0, ox[u:u + 1], oy[u:u + 1], op[u:u + 1], ov[u:u + 1], olen[u:u + 1],
                           owid[u:u + 1]) == k:  # fmt: skip
            vo = 0.0 if not math.isfinite(ov[u, k]) else ov[u, k]
            rel = (vo * math.cos(op[u, k]) - v[k] * math.cos(h[k]), vo * math.sin(op[u, k]) - v[k] * math.sin(h[k]))
            worst = max(worst, math.hypot(*rel))
    return worst
