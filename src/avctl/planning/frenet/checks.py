"""The checks of a plan's candidates, compiled: which (lateral, longitudinal) pairs the car can
drive (:func:`joint_feasible`: its steering and its rate, the lateral acceleration and the friction
circle, the road's speed cap, the drivable corridor), the Cartesian trajectory of a pair
(:func:`candidate_poses`), and their tests against the road users' predicted poses
(:func:`first_free`, :func:`collision_steps`; :func:`avctl.planning.collision.first_collision`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avctl.planning.collision import first_collision


@njit(cache=True)
def _lookup(table, i, q):  # type: ignore[no-untyped-def]
    """Linear interpolation in row ``i`` of an evenly spaced table at fractional index ``q``."""
    n = table.shape[1]
    if q <= 0.0:
        return table[i, 0]
    if q >= n - 1:
        return table[i, n - 1]
    k = int(q)
    w = q - k
    return table[i, k] * (1.0 - w) + table[i, k + 1] * w


@njit(cache=True)
def joint_feasible(  # type: ignore[no-untyped-def]
    sig_min, dsig, kappa, factor, sig_out, s_rel, sd, sdd, v_cap, front, a_lat_max, grip, kappa_rate_max, tol,
    rate_steps, dt, excess=0.0, relief_steps=1, kappa_max=np.inf,
):  # fmt: skip
    """Which (lateral, longitudinal) pairs the car can drive: ``out[i, j]``.

    ``kappa``, ``factor`` (lateral x stations): each lateral candidate's curvature and its arc
    length per route metre, on the station grid from ``sig_min`` every ``dsig``; ``sig_out``: where
    it leaves the drivable corridor; ``s_rel``, ``sd``, ``sdd`` (longitudinal x steps, ``dt``
    apart): the route station from the car, its rate and acceleration; ``v_cap`` the road's speed
    cap there. The curvature may change by at most ``kappa_rate_max`` per second over every
    ``rate_steps`` steps: the steering rate the car has, over the time its controller's preview
    spreads a change across (a polynomial's brief peak of curvature rate at its ends is spread,
    its change over that time is not), and be no tighter than ``kappa_max`` (the lock) where the
    pair drives (a lateral candidate tighter only beyond a slow pair's reach is no reason to drop
    it: measured, in DEU_Muc's 5 m turns the pairs a creeping car could drive were 3 of 1000). A
    car that starts beyond the lateral limit by ``excess``
    [m/s^2] (a recorded start into a bend at speed) may stay beyond it by as much, falling to none
    over ``relief_steps``: the present is what it is.
    """
    n_lat, n_lon, n_t = kappa.shape[0], s_rel.shape[0], s_rel.shape[1]
    out = np.zeros((n_lat, n_lon), dtype=np.bool_)
    w = max(1, min(rate_steps, n_t - 1))
    max_change = kappa_rate_max * w * dt
    kap = np.empty(n_t)
    for i in range(n_lat):
        for j in range(n_lon):
            if s_rel[j, n_t - 1] + front > sig_out[i]:
                continue
            ok = True
            for k in range(n_t):
                q = (s_rel[j, k] - sig_min) / dsig
                f = _lookup(factor, i, q)
                v = sd[j, k] * f
                if v > v_cap[j, k] + tol:
                    ok = False
                    break
                kap[k] = _lookup(kappa, i, q)
                if abs(kap[k]) > kappa_max:
                    ok = False
                    break
                a_lat = v * v * abs(kap[k])
                a_lon = sdd[j, k] * f
                more = excess * max(0.0, 1.0 - k / relief_steps)
                if a_lat > a_lat_max + more or a_lat * a_lat + a_lon * a_lon > (grip + more) ** 2:
                    ok = False
                    break
                if k >= w and abs(kap[k] - kap[k - w]) > max_change:
                    ok = False
                    break
            out[i, j] = ok
    return out


@njit(cache=True)
def candidate_poses(i, s_rel, sd, sdd, sig_min, dsig, xs, ys, th, kappa, factor):  # type: ignore[no-untyped-def]
    """The Cartesian trajectory of lateral candidate ``i`` driven along ``s_rel`` (one longitudinal
    candidate's stations from the car): x, y, heading, speed, acceleration, curvature."""
    n = s_rel.shape[0]
    x, y, h, v, a, k_ = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        q = (s_rel[k] - sig_min) / dsig
        f = _lookup(factor, i, q)
        x[k], y[k], h[k] = _lookup(xs, i, q), _lookup(ys, i, q), _lookup(th, i, q)
        v[k], a[k], k_[k] = sd[k] * f, sdd[k] * f, _lookup(kappa, i, q)
    return x, y, h, v, a, k_


@njit(cache=True)
def collision_steps(  # type: ignore[no-untyped-def]
    pairs_i, pairs_j, s_rel, sd, sdd, k_end, sig_min, dsig, xs, ys, th, kappa, factor, front, rear, half_w, ox, oy,
    op, ov, olen, owid, headway, ramp,
):  # fmt: skip
    """Each pair's first step touching a road user up to its step ``k_end[j]`` (within ``headway``
    [s] of it, ramped in over ``ramp`` steps: :func:`~avctl.planning.collision.first_collision`), or -1."""
    out = np.full(pairs_i.shape[0], -1, dtype=np.int64)
    for r in range(pairs_i.shape[0]):
        i, j = pairs_i[r], pairs_j[r]
        x, y, h, v, _, _ = candidate_poses(i, s_rel[j], sd[j], sdd[j], sig_min, dsig, xs, ys, th, kappa, factor)
        n = k_end[j] + 1
        out[r] = first_collision(
            x[:n], y[:n], h[:n], v[:n], front, rear, half_w, headway, ramp, ox, oy, op, ov, olen, owid
        )
    return out


@njit(cache=True)
def first_free(  # type: ignore[no-untyped-def]
    pairs_i, pairs_j, s_rel, sd, sdd, k_end, sig_min, dsig, xs, ys, th, kappa, factor, front, rear, half_w,
    headway_s, ramp_steps, ox, oy, op, ov, olen, owid,
):  # fmt: skip
    """The rank of the first pair (in the order given) whose trajectory touches no road user up to
    its step ``k_end[j]`` (where the run ends: the goal), or -1."""
    for r in range(pairs_i.shape[0]):
        i, j = pairs_i[r], pairs_j[r]
        x, y, h, v, _, _ = candidate_poses(i, s_rel[j], sd[j], sdd[j], sig_min, dsig, xs, ys, th, kappa, factor)
        n = k_end[j] + 1
        if first_collision(x[:n], y[:n], h[:n], v[:n], front, rear, half_w, headway_s, ramp_steps, ox, oy, op, ov,
                           olen, owid) < 0:  # fmt: skip
            return r
    return -1
