"""The sampling planner's primitives, compiled: longitudinal profiles along the route (polynomials,
ramps, the desired speed followed) and lateral manoeuvres as geometry (quintic offsets ``d(s)``).

Each longitudinal profile is sampled on the plan's time grid as position, speed, acceleration and
jerk along the route (one row a candidate); each lateral manoeuvre on an even grid of stations
``sigma`` from the car as the Cartesian curve it draws (Werling et al., ICRA 2010, eq. 3-5: the
heading and curvature of an offset ``d(s)`` from a reference of curvature ``kappa_r``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def polynomials(s0, v0, a0, p1, v1, T, quartic, hold, t):  # type: ignore[no-untyped-def]
    """Quintics from (s0, v0, a0) to (p1, v1, 0) at T, or quartics to speed v1 and no acceleration
    at T (the end position free, where ``quartic``); after T each drives on at its end speed, or
    stands (``hold``). Position, speed, acceleration, jerk (candidates x steps)."""
    n, m = p1.shape[0], t.shape[0]
    P, V, A, J = np.empty((n, m)), np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    c0, c1, c2 = s0, v0, 0.5 * a0
    for i in range(n):
        Ti = T[i]
        r1 = v1[i] - (c1 + 2.0 * c2 * Ti)
        r2 = -2.0 * c2
        if quartic[i]:
            c3 = (3.0 * r1 - r2 * Ti) / (3.0 * Ti * Ti)
            c4 = (-2.0 * r1 + r2 * Ti) / (4.0 * Ti**3)
            c5 = 0.0
        else:
            r0 = p1[i] - (c0 + c1 * Ti + c2 * Ti * Ti)
            c3 = (10.0 * r0 - 4.0 * r1 * Ti + 0.5 * r2 * Ti * Ti) / Ti**3
            c4 = (-15.0 * r0 + 7.0 * r1 * Ti - r2 * Ti * Ti) / Ti**4
            c5 = (6.0 * r0 - 3.0 * r1 * Ti + 0.5 * r2 * Ti * Ti) / Ti**5
        for k in range(m):
            tc = min(t[k], Ti)
            p = c0 + tc * (c1 + tc * (c2 + tc * (c3 + tc * (c4 + tc * c5))))
            v = c1 + tc * (2.0 * c2 + tc * (3.0 * c3 + tc * (4.0 * c4 + tc * 5.0 * c5)))
            if t[k] > Ti:
                if hold[i]:
                    v = 0.0
                else:
                    p += v * (t[k] - Ti)
                P[i, k], V[i, k], A[i, k], J[i, k] = p, v, 0.0, 0.0
            else:
                P[i, k], V[i, k] = p, v
                A[i, k] = 2.0 * c2 + tc * (6.0 * c3 + tc * (12.0 * c4 + tc * 20.0 * c5))
                J[i, k] = 6.0 * c3 + tc * (24.0 * c4 + tc * 60.0 * c5)
    return P, V, A, J


@njit(cache=True)
def throttle_rise(a, want, jerk_up, lag, jerk, dt):  # type: ignore[no-untyped-def]
    """How much a positive acceleration ``a`` may rise toward ``want`` in ``dt`` [m/s^2]: as the
    throttle's first-order lag ``lag`` [s] lets it (its share ``1 - exp(-dt / lag)`` of the step
    left), and at no more than ``jerk_up`` [m/s^3]; a negative one (releasing the brake) at ``jerk``.
    Measured: a jerk limit alone planned a launch from standing the car lagged 1 m/s behind."""
    if a < 0.0:
        return jerk * dt
    share = 1.0 - math.exp(-dt / lag) if lag > 0.0 else 1.0
    return min(max(want - a, 0.0) * share, jerk_up * dt)


@njit(cache=True)
def accel_cap(cap, v):  # type: ignore[no-untyped-def]
    """The largest acceleration at speed ``v`` [m/s^2] of a table ``cap`` at 0, 1, 2, ... m/s
    (held beyond its end)."""
    q = min(max(v, 0.0), cap.shape[0] - 1.0)
    k = min(int(q), cap.shape[0] - 2) if cap.shape[0] > 1 else 0
    if cap.shape[0] == 1:
        return cap[0]
    w = q - k
    return cap[k] * (1.0 - w) + cap[k + 1] * w


@njit(cache=True)
def ramps(s0, v0, a0, accels, targets, jerk_up, lag, jerk, t, cap):  # type: ignore[no-untyped-def]
    """Speed changes at constant accelerations ``accels`` (signed) [m/s^2] to ``targets`` [m/s],
    entered from ``a0`` and left at ``jerk`` [m/s^3] (a positive acceleration rising as
    :func:`throttle_rise` lets it, and no more than ``cap`` gives at the speed: :func:`accel_cap`),
    then held (a stop stands). A launch at the whole acceleration the car may plan, or a stop at
    the braking fallback's: what a polynomial, whose peak is half as much again as its mean, does
    not reach. Position, speed, acceleration, jerk (one row a ramp)."""
    n, m = accels.shape[0], t.shape[0]
    dt = t[1] - t[0] if m > 1 else 0.1
    P, V, A, J = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    for r in range(n):
        target = targets[r]
        s, v, a = s0, v0, a0
        for k in range(m):
            P[r, k], V[r, k], A[r, k] = s, v, a
            acc = min(accels[r], accel_cap(cap, v)) if accels[r] > 0.0 else accels[r]
            left = target - v
            # Ease off as the target nears: ramping the acceleration out at the jerk gains a^2 / 2J.
            ease = a * a / (2.0 * jerk) + abs(a) * dt
            want = acc if abs(left) > ease and left * acc > 0.0 else 0.0
            a_next = a + min(max(want - a, -jerk * dt), throttle_rise(a, want, jerk_up, lag, jerk, dt))
            v_next = v + 0.5 * (a + a_next) * dt
            if v_next < 0.0:  # standing: it stays
                v_next, a_next = 0.0, 0.0
            elif (v_next - target) * left > 0.0:  # past it: there, and held
                v_next = target
                if abs(a_next) <= jerk * dt:
                    a_next = 0.0
            J[r, k] = (a_next - a) / dt
            s += 0.5 * (v + v_next) * dt
            v, a = v_next, a_next
    return P, V, A, J


@njit(cache=True)
def tracking(s0, v0, a0, des_s, v_des, accels, decel, jerk_up, lag, jerk, t, cap):  # type: ignore[no-untyped-def]
    """Drives that follow the desired speed along the route (``des_s``, ``v_des``), speeding up at
    ``accels`` [m/s^2] (no more than ``cap`` gives at the speed: :func:`accel_cap`) and slowing at
    up to ``decel``, the acceleration changing at no more than ``jerk`` [m/s^3] (a positive one
    rising as :func:`throttle_rise` lets it): the speed planner's profile (braked into before each
    bend, no faster than the goal's timing) as a candidate, which no single polynomial is.
    Position, speed, acceleration, jerk (one row a drive)."""
    n, m = accels.shape[0], t.shape[0]
    dt = t[1] - t[0] if m > 1 else 0.1
    P, V, A, J = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    for r in range(n):
        s, v, a = s0, v0, a0
        for k in range(m):
            P[r, k], V[r, k], A[r, k] = s, v, a
            # The slowest speed wanted within a second ahead (the jerk limit lags a change of
            # acceleration by up to half a second), reached within the acceleration limits.
            want = min(
                np.interp(s + v * dt, des_s, v_des),
                np.interp(s + 0.5 * v + 1.0, des_s, v_des),
                np.interp(s + v + 2.0, des_s, v_des),
            )
            a_want = min(max((want - v) / dt, -decel), accels[r], accel_cap(cap, v))
            a_next = a + min(max(a_want - a, -jerk * dt), throttle_rise(a, a_want, jerk_up, lag, jerk, dt))
            v_next = max(v + 0.5 * (a + a_next) * dt, 0.0)
            if v_next == 0.0:
                a_next = 0.0
            J[r, k] = (a_next - a) / dt
            s += 0.5 * (v + v_next) * dt
            v, a = v_next, a_next
    return P, V, A, J


@njit(cache=True)
def quintic_offsets(d0, dp0, dpp0, dT, L):  # type: ignore[no-untyped-def]
    """Coefficients (6 x manoeuvres) of the quintics ``d(sigma)`` from (d0, d0', d0'') to (dT, 0, 0)
    at sigma = L."""
    n = dT.shape[0]
    c = np.empty((6, n))
    for i in range(n):
        Li = L[i]
        r0 = dT[i] - (d0 + dp0 * Li + 0.5 * dpp0 * Li * Li)
        r1 = -(dp0 + dpp0 * Li)
        r2 = -dpp0
        c[0, i], c[1, i], c[2, i] = d0, dp0, 0.5 * dpp0
        c[3, i] = (10.0 * r0 - 4.0 * r1 * Li + 0.5 * r2 * Li * Li) / Li**3
        c[4, i] = (-15.0 * r0 + 7.0 * r1 * Li - r2 * Li * Li) / Li**4
        c[5, i] = (6.0 * r0 - 3.0 * r1 * Li + 0.5 * r2 * Li * Li) / Li**5
    return c


@njit(cache=True)
def _edge_at(edge, k, shift, ds):  # type: ignore[no-untyped-def]
    """The corridor edge ``edge`` (on the station grid, ``ds`` apart) ``shift`` metres from grid
    station ``k``, linearly interpolated (held at the grid's ends)."""
    q = k + shift / ds
    m = edge.shape[0]
    if q <= 0.0:
        return edge[0]
    if q >= m - 1:
        return edge[m - 1]
    j = int(q)
    w = q - j
    return edge[j] * (1.0 - w) + edge[j + 1] * w


@njit(cache=True)
def corridor_excess(d, dth, kappa_r, k, front, rear, half, left, right, ds):  # type: ignore[no-untyped-def]
    """How far the footprint (``front`` ahead of and ``rear`` behind its reference point, ``half``
    to either side [m]) reaches past the corridor's edges ``left`` and ``right`` (on the station
    grid ``ds`` apart) at grid station ``k``, offset ``d`` and heading ``dth`` from the route, which
    curves at ``kappa_r`` [m] (<= 0: inside). Each corner is judged at its own station and offset:
    a corner ``l`` ahead along the heading and ``w`` beside it lies ``l cos - w sin`` on along the
    route and ``d + l sin + w cos - kappa l^2 / 2`` from it (to second order: on a tight urban curve,
    a straight body's front and rear corners swing out by ``l^2 / 2R``); the sides at the reference
    point too."""
    c, s = math.cos(dth), math.sin(dth)
    worst = max(d + half * c - left[k], right[k] - (d - half * c))
    for ell in (front, -rear):
        for w in (half, -half):
            dc = d + ell * s + w * c - 0.5 * kappa_r * ell * ell
            shift = ell * c - w * s
            worst = max(worst, dc - _edge_at(left, k, shift, ds), _edge_at(right, k, shift, ds) - dc)
    return worst


@njit(cache=True)
def lateral_geometry(c, L, sig, xr, yr, hr, kr, dkr, left, right, half, front, rear):  # type: ignore[no-untyped-def]
    """The curves the offsets ``d(sigma)`` (coefficients ``c``, lengths ``L``) draw beside a
    reference sampled at the stations ``sig`` from the car (position, heading, curvature and its
    slope ``xr, yr, hr, kr, dkr``; the drivable corridor's edges ``left``, ``right``): position,
    heading, curvature, arc length per route metre, offset; the
    integral of the offset's jerk squared; the first station ahead where a footprint ``half`` wide,
    reaching ``front`` ahead and ``rear`` behind, leaves the corridor further than it already is at
    the car (:func:`corridor_excess`; inf: never); whether the reference's centre of curvature stays
    clear."""
    n, m = c.shape[1], sig.shape[0]
    x, y, th, kap = np.empty((n, m)), np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    fac, dd = np.empty((n, m)), np.empty((n, m))
    jerk2, out, clear = np.zeros(n), np.full(n, np.inf), np.ones(n, dtype=np.bool_)
    ds = sig[1] - sig[0] if m > 1 else 0.5
    here = 0
    while here < m - 1 and sig[here] < 0.0:  # the car's own station
        here += 1
    for i in range(n):
        start = np.inf  # the excess where the car is: no candidate is blamed for it
        for k in range(m):
            q = sig[k]
            if q < 0.0:  # behind the car: on along its slope
                d, d1, d2, d3 = c[0, i] + c[1, i] * q, c[1, i], 0.0, 0.0
            else:
                u = min(q, L[i])
                d = c[0, i] + u * (c[1, i] + u * (c[2, i] + u * (c[3, i] + u * (c[4, i] + u * c[5, i]))))
                d1 = c[1, i] + u * (2.0 * c[2, i] + u * (3.0 * c[3, i] + u * (4.0 * c[4, i] + u * 5.0 * c[5, i])))
                d2 = 2.0 * c[2, i] + u * (6.0 * c[3, i] + u * (12.0 * c[4, i] + u * 20.0 * c[5, i]))
                d3 = 6.0 * c[3, i] + u * (24.0 * c[4, i] + u * 60.0 * c[5, i])
                if q > L[i]:
                    d1, d2, d3 = 0.0, 0.0, 0.0
            one = 1.0 - kr[k] * d
            if one <= 0.2:
                clear[i] = False
                one = 0.2
            dth = math.atan2(d1, one)
            cs = math.cos(dth)
            x[i, k] = xr[k] - d * math.sin(hr[k])
            y[i, k] = yr[k] + d * math.cos(hr[k])
            th[i, k] = hr[k] + dth
            kap[i, k] = ((d2 + (dkr[k] * d + kr[k] * d1) * math.tan(dth)) * cs * cs / one + kr[k]) * cs / one
            fac[i, k] = one / cs
            dd[i, k] = d
            jerk2[i] += d3 * d3 * ds
            if q >= 0.0 and out[i] == np.inf:
                excess = corridor_excess(d, dth, kr[k], k, front, rear, half, left, right, ds)
                if k == here:
                    start = max(excess, 0.0) + 1e-6
                elif excess > start:
                    out[i] = q
    return x, y, th, kap, fac, dd, jerk2, out, clear
