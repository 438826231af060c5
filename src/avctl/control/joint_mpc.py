"""The joint LPV-MPC: steering and acceleration in one QP (the paper's future work; ours).

The lateral half is the E-MPC's (:mod:`avctl.control.mpc`): the bicycle model of eq. 8 in the
errors to the path with the steering lag, rebuilt every step at the speed and the RLS stiffnesses,
the stage targets, the Riccati terminal cost, the disturbance estimate, eq. 25's cost. The
longitudinal half extends it along the path: the station error ``e_s`` against a timed plan, the
speed's deviation ``dv`` from the scheduling speed ``v0`` and the acceleration ``a`` behind a
first-order powertrain and brake lag ``tau_a``, driven by an acceleration command::

    e_s' = dv - (v_ref(t) - v0)      dv' = a + d_a      a' = (u_a - a) / tau_a

(``d_a``: the acceleration the model misses, estimated from its one-step speed error like the
lateral disturbance). The two halves are coupled where a slower car needs less yaw rate: the path
turns at ``(v0 + dv) kappa``, so ``e_psi' = r - v0 kappa - kappa dv`` (first order in ``dv`` over
a sample: ``kappa`` changes along the horizon, so the model is time-varying over it). The state
``xi = [v_y, e_psi, r, e_y, delta, u_s, e_s, dv, a, u_a]`` carries both last inputs (eq. 21's
incremental form); the moves are ``z = [du_s (N_c), du_a (N_c), eps_lat, eps_grip, eps_speed]``.

Cost: eq. 20's stage weights, all alike (``joint.cost = "standard"``), or eq. 25's ``beta^-j``
(``"enhanced"``), on both axes: the E-MPC's outputs and steering increments,
and ``q_speed (v - v_ref)^2``, ``q_station e_s^2`` (timed plans) and ``r_jerk (du_a / T_s)^2``;
each slack costs ``rho eps^2 + rho_linear eps`` (an exact penalty). Constraints:

* hard: the steering bound (eq. 23 with eq. 15) and step, the acceleration bounds and the jerk;
* softened by ``eps_lat`` (in units of each bound, as the E-MPC's): eq. 13's side slip on ``v_y``
  and the lateral error;
* softened by ``eps_grip``: the friction ellipse ``(s a_x)^2 + a_y^2 <= (margin mu_hat g)^2`` as
  tangent facets around it, one at each stage's reference point (``a_x = a``, ``a_y`` the path's
  need at the predicted speed, ``v0^2 kappa + 2 v0 kappa dv``: path first, the ellipse limits
  the pedals, never the steering), where ``s`` is what driving or braking takes of the most
  loaded axle's grip (:func:`~avctl.vehicle.params.axle_grip_share`);
* softened by ``eps_speed``: the speed never above the planner's, unless the car is faster now
  (the bound never asks for braking: it keeps the car from speeding up past the plan, and the cost
  slows it down). A bound the lags cannot meet costs its own slack, not the grip's. And the
  acceleration rises (the brake released, the throttle applied) no faster than the pedal logic
  lets the wheel force rise (:attr:`JointLimits.rise_jerk_mps3`).

The speed the cost tracks is the planner's where the grip the bend leaves can reach it.

A failed solve re-plans without the softened rows, then falls back to the last good sequence.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from avctl.control.dense import matvec, put2
from avctl.control.lpv_model import LX, BicycleParams, expm_held, scheduled_model
from avctl.control.mpc import (
    INF,
    Q_FLOOR,
    cost_output_matrix,
    cost_terms,
    held_sequence,
    lateral_stage_weights,
    output_weight_matrix,
    riccati_cost_to_go,
    steady_states,
    steering_limits_of,
)
from avctl.control.qp import QPStatus, solve_qp
from avctl.control.stability import kinematic_sideslip_rad
from avctl.settings.control import JointSettings, MPCSettings
from avctl.vehicle.params import GRAVITY_MPS2

N_OUT = 6
"""The cost's outputs: the E-MPC's four ``[e_y, e_psi, r - r_ref, de_y/dt]``, speed, station."""


@dataclass(frozen=True)
class JointLimits:
    """The longitudinal bounds of the joint QP (the steering's are the E-MPC's)."""

    accel_max_mps2: float
    decel_max_mps2: float
    jerk_max_mps3: float
    accel_lag_s: tuple[float, float]
    """The powertrain's and the brakes' lag [s]: the model takes the first while driving, the
    second while braking (scheduled on the last command's sign)."""
    grip_share: tuple[float, float] = (1.0, 1.0)
    """What driving and braking at ``a_x`` take of the most loaded axle's grip, per the share a
    turn takes at ``a_y`` of the same size (:func:`~avctl.vehicle.params.axle_grip_share`): on a front-driven car the
    front tyres carry all the traction on 58 % of the weight, so the friction ellipse in the
    car's accelerations is 1 / 0.58 narrower driving than the circle."""
    rise_jerk_mps3: float = 0.0
    """The pedal logic's limit on the rise of the wheel force over the mass [m/s^3]
    (``pid.jerk_max_mps3``): the predicted acceleration rises no faster (0: no such rows)."""


class JointStep(NamedTuple):
    """One joint step's outcome."""

    steer_rad: float
    accel_mps2: float
    """The acceleration command, ``u_a_prev + du_a_0`` [m/s^2]."""
    du_steer: np.ndarray
    du_accel: np.ndarray
    status: QPStatus
    fallback: bool
    slack: float
    """The largest of the three slacks (NaN when it fell back to the last sequence)."""
    solve_time_s: float
    step_time_s: float
    iterations: int
    predicted: np.ndarray
    """Predicted ``[e_y, e_psi, v, a_x, a_y]`` at the end of each interval (N_p x 5)."""
    steer_bound_rad: float
    next_free: np.ndarray
    """The next augmented state without a move (for the disturbance estimates)."""
    next_move: np.ndarray
    """Its response to the moves (n x 2)."""
    disturbance_input: np.ndarray
    """Its response to the lateral disturbance ``[a_y, r_dot]`` (n x 2)."""


@njit(cache=True)
def longitudinal_block(tau, ts):  # type: ignore[no-untyped-def]
    """The exact discrete ``[e_s, dv, a]`` over ``ts`` with the command, ``d_a`` and the unit drive
    of ``e_s`` (``-(v_ref - v0)`` per second) held: ``(Phi 3x3, Gamma 3x3)``."""
    a = np.zeros((3, 3))
    a[0, 1] = ts
    a[1, 2] = ts
    a[2, 2] = -ts / tau
    w = np.zeros((3, 3))
    w[2, 0] = ts / tau  # the command drives the lag
    w[1, 1] = ts  # the missed acceleration drives the speed
    w[0, 2] = ts  # the drive of the station error
    return expm_held(a, w)


@njit(cache=True)
def joint_model(v0, cf, cr, car, ts, zoh, lag, tau):  # type: ignore[no-untyped-def]
    """The joint augmented model at the schedule ``(v0, cf, cr)``, without the coupling:
    ``(A0, B, E, G, L)``: ``A0`` (n x n), ``B`` (n x 2), the lateral ``E`` column of the path's
    yaw rate and ``G`` of its disturbance (n x 2), ``L`` (n x 2) the longitudinal columns of
    ``d_a`` and of the station error's drive. Returns also the lateral block size."""
    a_l, b_l, e_l, _, g_l = scheduled_model(v0, cf, cr, car[0], car[1], car[2], car[3], ts, zoh, lag)
    n_l = a_l.shape[0]
    n = n_l + 4
    phi, gam = longitudinal_block(tau, ts)
    a = np.zeros((n, n))
    put2(a, a_l, 0, 0)
    put2(a, phi, n_l, n_l)
    for i in range(3):
        a[n_l + i, n_l + 3] = gam[i, 0]
    a[n_l + 3, n_l + 3] = 1.0
    b = np.zeros((n, 2))
    e = np.zeros((n, 1))
    g = np.zeros((n, 2))
    for i in range(n_l):
        b[i, 0] = b_l[i, 0]
        e[i, 0] = e_l[i, 0]
        g[i, 0] = g_l[i, 0]
        g[i, 1] = g_l[i, 1]
    lon = np.zeros((n, 2))
    for i in range(3):
        b[n_l + i, 1] = gam[i, 0]
        lon[n_l + i, 0] = gam[i, 1]
        lon[n_l + i, 1] = gam[i, 2]
    b[n_l + 3, 1] = 1.0
    return a, b, e, g, lon, n_l


@njit(cache=True)
def ltv_response(a0, b, kappa, w, xi0, n_c, n_l, v0, ts):  # type: ignore[no-untyped-def]
    """The free states (N_p x n) and their response to the moves ``Theta`` (N_p x n x 2 N_c) of
    ``xi_(j+1) = A_j xi_j + B du_j + w_j`` (moves beyond ``N_c`` zero), where ``A_j`` is ``a0``
    with the coupling of the path's curvature ``kappa[j]`` to the speed: ``e_psi`` loses
    ``kappa (dv ts + a ts^2 / 2)`` and ``e_y`` ``v0 kappa dv ts^2 / 2`` over the interval."""
    n_p, n = w.shape[0], a0.shape[0]
    dv, acc = n_l + 1, n_l + 2
    x = np.empty((n_p, n))
    theta = np.zeros((n_p, n, 2 * n_c))
    prev = xi0.copy()
    prev_t = np.zeros((n, 2 * n_c))
    # ``a0`` is block diagonal (the lateral block, then the longitudinal one), and the moves from
    # stage j on have not moved the states before it: only the nonzero products are summed (the
    # zeros they leave out add nothing, bit for bit).
    for j in range(n_p):
        k = kappa[j]
        started = min(j, n_c)
        for r in range(n):
            lo, hi = (0, n_l) if r < n_l else (n_l, n)
            s = w[j, r]
            for m in range(lo, hi):
                s += a0[r, m] * prev[m]
            x[j, r] = s
            for block in range(2):
                for i in range(started):
                    c = block * n_c + i
                    t = 0.0
                    for m in range(lo, hi):
                        t += a0[r, m] * prev_t[m, c]
                    theta[j, r, c] = t
        # The coupling (first order over the interval).
        cp_v, cp_a, cy_v = -k * ts, -0.5 * k * ts * ts, -0.5 * k * v0 * ts * ts
        x[j, LX.PSI] += cp_v * prev[dv] + cp_a * prev[acc]
        x[j, LX.Y] += cy_v * prev[dv]
        for i in range(started):
            c = n_c + i  # only the acceleration's moves reach the speed
            theta[j, LX.PSI, c] += cp_v * prev_t[dv, c] + cp_a * prev_t[acc, c]
            theta[j, LX.Y, c] += cy_v * prev_t[dv, c]
        if j < n_c:
            for r in range(n):
                theta[j, r, j] += b[r, 0]
                theta[j, r, n_c + j] += b[r, 1]
        for r in range(n):
            prev[r] = x[j, r]
            for c in range(2 * n_c):
                prev_t[r, c] = theta[j, r, c]
    return x, theta


@njit(cache=True)
def joint_outputs(n, n_l, v0):  # type: ignore[no-untyped-def]
    """``C`` (6 x n): the E-MPC's four outputs on the lateral block, the speed and the station."""
    c = np.zeros((N_OUT, n))
    put2(c, cost_output_matrix(n_l, v0), 0, 0)
    c[4, n_l + 1] = 1.0
    c[5, n_l] = 1.0
    return c


@njit(cache=True)
def block_cost_to_go(a, b, start, size, col, c, weights, o0, n_o, r):  # type: ignore[no-untyped-def]
    """The Riccati cost-to-go of one block of the joint model (states ``start`` to
    ``start + size``, input ``col``, outputs ``o0`` to ``o0 + n_o``; the coupling left out)."""
    ab = np.empty((size, size))
    bb = np.empty((size, 1))
    for i in range(size):
        bb[i, 0] = b[start + i, col]
        for k in range(size):
            ab[i, k] = a[start + i, start + k]
    cb = np.zeros((n_o, size))
    wb = np.empty(n_o)
    for o in range(n_o):
        wb[o] = weights[o0 + o]
        for k in range(size):
            cb[o, k] = c[o0 + o, start + k]
    return riccati_cost_to_go(ab, bb, output_weight_matrix(cb, wb, Q_FLOOR), r)


@njit(cache=True)
def terminal_weight(a, b, n_l, c, weights, r_steer, p_lon, scale):  # type: ignore[no-untyped-def]
    """The terminal cost's ``P``, block diagonal and scaled by ``scale``: the lateral block's
    Riccati cost-to-go at this schedule, and the longitudinal one's ``p_lon``
    (:meth:`JointMPC.longitudinal_cost_to_go`: it depends on the lag and the weights alone)."""
    n = a.shape[0]
    p = np.zeros((n, n))
    if scale <= 0.0:
        return p
    pl = block_cost_to_go(a, b, 0, n_l, 0, c, weights, 0, 4, r_steer)
    for i in range(n_l):
        for k in range(n_l):
            p[i, k] = scale * pl[i, k]
    for i in range(4):
        for k in range(4):
            p[n_l + i, n_l + k] = scale * p_lon[i, k]
    return p


@njit(cache=True)
def assemble_joint_qp(  # type: ignore[no-untyped-def]
    x,
    station_error,
    speed_offset,
    accel,
    u_steer,
    u_accel,
    kappa,
    v_end,
    v_now,
    speed_tolerance,
    dist,
    d_accel,
    y_ref,
    v0,
    cf,
    cr,
    car,
    ts,
    zoh,
    lag,
    tau,
    weights,
    w_out,
    r_w,
    terminal_scale,
    r_steer,
    p_lon,
    rho,
    rho_lin,
    slack_max,
    du_max,
    steer_bound,
    accel_bounds,
    jerk_step,
    state_idx,
    state_lim,
    grip,
    facets,
    ax_scale,
    rise_step,
    plan_terminal,
):
    """One step's joint QP ``(H, f, G, bu, bl)`` and the pieces of its prediction.

    ``x`` the lateral state, then ``e_s``, ``dv`` (below zero only under the scheduling floor) and
    ``a``; the last inputs ``u_steer, u_accel``; per stage the path's
    curvature and the reference speed at the end of each interval (``v_now`` now); the speed's
    bound is that plus ``speed_tolerance``, or what braking at the limit reaches from the car's
    speed where that is higher (no bound the car cannot meet); ``dist`` the lateral disturbance,
    ``d_accel`` the longitudinal one; ``grip`` the friction ellipse's radius [m/s^2];
    ``facets`` the facets' angles from each stage's reference point [rad]; ``ax_scale`` what
    driving and braking take of the grip per m/s^2 of ``a_x`` (:attr:`JointLimits.grip_share`);
    ``plan_terminal``: the horizon ends on the plan's acceleration (else at a steady speed)."""
    a0, b, e, g_all, lon, n_l = joint_model(v0, cf, cr, car, ts, zoh, lag, tau)
    n, n_p, n_c = a0.shape[0], kappa.shape[0], r_w.shape[0] // 2
    r_ref = np.empty(n_p)  # the path's yaw rate at v0
    v_mid = np.empty(n_p)
    v_max = np.empty(n_p)
    a_ref = np.empty(n_p)
    # The speed to track: the planner's, where the grip the bend leaves can reach it (driving at
    # most sqrt(grip^2 - a_y^2) / s from the car's speed); beyond that its cost would trade the
    # path for speed. The bound stays the planner's.
    v_target = np.empty(n_p)
    reach = v0 + speed_offset
    for j in range(n_p):
        ay = v0 * v0 * kappa[j]
        reach += ts * math.sqrt(max(grip * grip - ay * ay, 0.0)) / ax_scale[0]
        v_max[j] = v_end[j] + speed_tolerance
        v_target[j] = min(v_end[j], reach)
    v_end = v_target
    for j in range(n_p):
        r_ref[j] = v0 * kappa[j]
        before = v_now if j == 0 else v_end[j - 1]
        v_mid[j] = 0.5 * (before + v_end[j])
        a_ref[j] = (v_end[j] - before) / ts
    n_mv = 2 * n_c
    n_z = n_mv + 3
    xi0 = np.zeros(n)
    for i in range(n_l - 1):
        xi0[i] = x[i]
    xi0[n_l - 1] = u_steer
    xi0[n_l] = station_error
    xi0[n_l + 1] = speed_offset
    xi0[n_l + 2] = accel
    xi0[n_l + 3] = u_accel
    u_prev = np.array((u_steer, u_accel))
    g_dist = matvec(g_all, dist)
    # The lateral block's stage targets, as the E-MPC's (its E and G columns on that block).
    a_l = np.empty((n_l, n_l))
    e_l = np.empty((n_l, 1))
    g_l = np.empty(n_l)
    for i in range(n_l):
        e_l[i, 0] = e[i, 0]
        g_l[i] = g_dist[i]
        for k in range(n_l):
            a_l[i, k] = a0[i, k]
    # The targets turn at the path's yaw rate at the reference speed: a car speeding up in a bend
    # is to turn faster (the coupling predicts it so), and the cost is not to hold it back.
    r_path = np.empty(n_p)
    for j in range(n_p):
        r_path[j] = kappa[j] * v_mid[j]
    targets = steady_states(a_l, e_l, r_path, g_l)
    w = np.zeros((n_p, n))
    y_ref_all = np.zeros((n_p, N_OUT))
    for j in range(n_p):
        for r in range(n):
            w[j, r] = e[r, 0] * r_ref[j] + g_dist[r] + lon[r, 0] * d_accel - lon[r, 1] * (v_mid[j] - v0)
        y_ref_all[j, 1] = targets[j, LX.PSI]
        y_ref_all[j, 2] = r_path[j]
        y_ref_all[j, 4] = v_end[j] - v0
    xi_terminal = np.zeros(n)
    for i in range(n_l):
        xi_terminal[i] = targets[n_p - 1, i]
    xi_terminal[n_l + 1] = v_end[n_p - 1] - v0
    # The terminal cost's steady state: the plan's acceleration at the horizon's end (a steady
    # speed has the loop let go of every braking ramp the horizon ends in).
    a_end = a_ref[n_p - 1] if plan_terminal else 0.0
    xi_terminal[n_l + 2] = a_end - d_accel
    xi_terminal[n_l + 3] = a_end - d_accel
    if y_ref.shape[0] > 0:
        for j in range(n_p):
            y_ref_all[j, 0] = y_ref[j, 0]
            y_ref_all[j, 1] += y_ref[j, 1]
            y_ref_all[j, 3] = v0 * math.tan(y_ref[j, 1])
        xi_terminal[LX.Y] += y_ref[n_p - 1, 0]
    c = joint_outputs(n, n_l, v0)
    p_terminal = terminal_weight(a0, b, n_l, c, weights, r_steer, p_lon, terminal_scale)
    x_free, theta = ltv_response(a0, b, kappa, w, xi0, n_c, n_l, v0, ts)
    if plan_terminal and rise_step < INF:
        # Braking harder than the plan at the horizon's end, the car loses (a_end - a)^2 / (2 j)
        # more speed while the pedals release at their jerk ``j`` (the terminal cost's model
        # releases at once): it is to end that much above the plan, read on the free response,
        # and no further above than the horizon's fastest release reaches (a target it cannot
        # meet would buy the release rows' slack).
        short = a_end - (x_free[n_p - 1, n_l + 2] + d_accel)
        if short > 0.0:
            loss = 0.5 * short * short * ts / rise_step
            reach = x_free[n_p - 1, n_l + 1] + 0.5 * n_p * (n_p + 1) * rise_step * ts - xi_terminal[n_l + 1]
            xi_terminal[n_l + 1] += min(loss, max(reach, 0.0))
    y_free = np.zeros((n_p, N_OUT))
    gamma = np.zeros((n_p, N_OUT, n_mv))
    for j in range(n_p):
        for o in range(N_OUT):
            for r in range(n):
                if c[o, r] != 0.0:
                    y_free[j, o] += c[o, r] * x_free[j, r]
                    for k in range(n_mv):
                        gamma[j, o, k] += c[o, r] * theta[j, r, k]
    q_stack = np.empty((n_p, N_OUT))
    for j in range(n_p):
        for o in range(N_OUT):
            q_stack[j, o] = w_out[j] * weights[o]
        # Near the grip's limit in a bend the speed yields to the path: its weight falls with the
        # share of the grip the path's lateral acceleration takes, ``1 - share^2`` (at half the
        # grip 0.75, at 0.9 of it 0.19; ``bench_limits.py``: worse than the pair on 46 cases of
        # 120 against 48 with ``1 - share^4``).
        share = min(abs(v0 * v0 * kappa[j]) / grip, 1.0)
        q_stack[j, 4] *= max(1.0 - share**2, 0.05)
    h, f = cost_terms(y_free, y_ref_all, gamma, theta, x_free, q_stack, r_w, p_terminal, xi_terminal, n_z)
    for k in range(3):
        h[n_mv + k, n_mv + k] = 2.0 * rho
        f[n_mv + k] = rho_lin
    g, bu, bl = joint_rows(
        x_free, theta, u_prev, kappa, v_end, v_max, a_ref, v0, n_l, n_c, slack_max, du_max, steer_bound,
        accel_bounds, jerk_step, state_idx, state_lim, grip, facets, ax_scale, v0 + speed_offset, accel, rise_step,
    )  # fmt: skip
    # The prediction's pieces: [e_y, e_psi, v, a_x, a_y] per stage, free and per move.
    pred_free = np.empty((n_p, 5))
    pred_move = np.empty((n_p, 5, n_mv))
    rows = np.array([LX.Y, LX.PSI, n_l + 1, n_l + 2])
    for j in range(n_p):
        for o in range(4):
            pred_free[j, o] = x_free[j, rows[o]]
            for k in range(n_mv):
                pred_move[j, o, k] = theta[j, rows[o], k]
        pred_free[j, 2] += v0
        pred_free[j, 4] = v0 * x_free[j, LX.R] + v0 * kappa[j] * x_free[j, n_l + 1]
        for k in range(n_mv):
            pred_move[j, 4, k] = v0 * theta[j, LX.R, k] + v0 * kappa[j] * theta[j, n_l + 1, k]
    next_state = np.empty((n, 5))
    ax = matvec(a0, xi0)
    for r in range(n):
        next_state[r, 0] = ax[r] + w[0, r]
        next_state[r, 1] = b[r, 0]
        next_state[r, 2] = b[r, 1]
        next_state[r, 3] = g_all[r, 0]
        next_state[r, 4] = g_all[r, 1]
    next_state[LX.PSI, 0] += -kappa[0] * ts * xi0[n_l + 1] - 0.5 * kappa[0] * ts * ts * xi0[n_l + 2]
    next_state[LX.Y, 0] += -0.5 * kappa[0] * v0 * ts * ts * xi0[n_l + 1]
    return h, f, g, bu, bl, pred_free, pred_move, next_state


@njit(cache=True)
def joint_rows(  # type: ignore[no-untyped-def]
    x_free, theta, u_prev, kappa, v_end, v_max, a_ref, v0, n_l, n_c, slack_max, du_max, steer_bound,
    accel_bounds, jerk_step, state_idx, state_lim, grip, facets, ax_scale, v_car, accel_now, rise_step,
):  # fmt: skip
    """The joint QP's rows (G, bu, bl): the simple bounds of z, the steering's and the
    acceleration's N_c input rows, the lateral state rows (two a bound, softened by ``eps_lat``),
    and per stage the speed bound and the friction facets (softened by ``eps_grip``)."""
    n_p = x_free.shape[0]
    n_mv = 2 * n_c
    n_z = n_mv + 3
    eps_lat, eps_grip, eps_speed = n_mv, n_mv + 1, n_mv + 2
    n_con = state_idx.shape[0]
    n_f = facets.shape[0]
    n_lat = 2 * n_con * n_p
    n_general = 2 * n_c + n_lat + n_p + n_f * n_p + n_p
    g = np.zeros((n_general, n_z))
    bu = np.empty(n_z + n_general)
    bl = np.empty(n_z + n_general)
    for k in range(n_c):
        bu[k], bl[k] = du_max, -du_max
        bu[n_c + k], bl[n_c + k] = jerk_step, -jerk_step
    for k in (eps_lat, eps_grip, eps_speed):
        bu[k], bl[k] = slack_max, 0.0
    a_hi, a_lo = accel_bounds[0], -accel_bounds[1]
    for k in range(n_c):
        for i in range(k + 1):
            g[k, i] = 1.0
            g[n_c + k, n_c + i] = 1.0
        lim = max(steer_bound, abs(u_prev[0]) - du_max * (k + 1))  # eq. 23, relaxed as the E-MPC's
        bu[n_z + k], bl[n_z + k] = lim - u_prev[0], -lim - u_prev[0]
        hi = max(a_hi, u_prev[1] - jerk_step * (k + 1))
        lo = min(a_lo, u_prev[1] + jerk_step * (k + 1))
        bu[n_z + n_c + k], bl[n_z + n_c + k] = hi - u_prev[1], lo - u_prev[1]
    row = 2 * n_c
    half = n_con * n_p
    for j in range(n_p):
        for q in range(n_con):
            state, limit = state_idx[q], state_lim[q]
            r, r2 = row + n_con * j + q, row + half + n_con * j + q
            if limit >= INF:
                bu[n_z + r], bl[n_z + r] = INF, -INF
                bu[n_z + r2], bl[n_z + r2] = INF, -INF
                continue
            free = x_free[j, state]
            for k in range(n_mv):
                g[r, k] = theta[j, state, k] / limit
                g[r2, k] = -g[r, k]
            g[r, eps_lat] = g[r2, eps_lat] = -1.0
            bu[n_z + r], bl[n_z + r] = 1.0 - free / limit, -INF
            bu[n_z + r2], bl[n_z + r2] = 1.0 + free / limit, -INF
    row += n_lat
    dv, acc = n_l + 1, n_l + 2
    # The bound never asks the car to brake: it is never below the car's speed now, nor below the
    # lowest speed the model reaches braking at half the jerk and half the grip from now (a car
    # still speeding up behind the lag). It keeps the car from speeding up past the planner's
    # speed; slowing down to it is the cost's, whose weight yields to the path near the grip.
    # Measured on ``bench_limits.py``: with the bound at the planner's speed, a planner that
    # lowered its speed on a falling friction estimate had the car brake past the grip in a lane
    # change's transition (the Falcone double lane change at mu 0.5: 0.39 m against the pair's
    # 0.02 m; 0.04 m with this bound).
    lowest = np.empty(n_p)
    u, du_brake = u_prev[1], np.zeros(n_c)
    for k in range(n_c):
        ay = v0 * v0 * kappa[k]
        brake = 0.5 * min(accel_bounds[1], math.sqrt(max(grip * grip - ay * ay, 0.0)) / ax_scale[1])
        nxt = max(u - 0.5 * jerk_step, -brake) if u > -brake else u
        du_brake[k], u = nxt - u, nxt
    for j in range(n_p):
        lowest[j] = x_free[j, dv]
        for k in range(n_c):
            lowest[j] += theta[j, dv, n_c + k] * du_brake[k]
        v_max[j] = max(v_max[j], v0 + lowest[j], v_car)
    for j in range(n_p):
        # The speed bound, per m/s: v - v_max <= eps_speed (in units of the bound itself, a slack
        # of 0.01 would be 0.15 m/s at 15 m/s, and its multiplier above the exact penalty).
        scale = 1.0
        r = row + j
        for k in range(n_mv):
            g[r, k] = theta[j, dv, k] / scale
        g[r, eps_speed] = -1.0
        bu[n_z + r], bl[n_z + r] = (v_max[j] - v0 - x_free[j, dv]) / scale, -INF
    row += n_p
    for j in range(n_p):
        # Facets tangent to the friction circle around the stage's reference point, in the
        # coordinates (s a_x, a_y) where s is what driving or braking takes of the grip: each
        # facet takes its side's s, exact on its side and looser than the ellipse on the other.
        # Path first: a_y is what the path needs at the predicted speed, v^2 kappa to first
        # order in dv, not the model's v r: the ellipse then decides how much the car may brake
        # or drive, never how far it may steer. With v r the facets held back the steering where
        # the linear tyre overstates the side force (the 70 km/h circle's entry: 0.71 m against
        # the pair's 0.36; with the path's need 0.39).
        ay_ref = v0 * v0 * kappa[j]
        centre = math.atan2(ay_ref, a_ref[j] * ax_scale[0 if a_ref[j] >= 0.0 else 1])
        for q in range(n_f):
            th = centre + facets[q]
            cx, cy = math.cos(th) / grip, math.sin(th) / grip
            cx *= ax_scale[0 if cx >= 0.0 else 1]
            r = row + n_f * j + q
            free = cx * x_free[j, acc] + cy * (ay_ref + 2.0 * v0 * kappa[j] * x_free[j, dv])
            for k in range(n_mv):
                g[r, k] = cx * theta[j, acc, k] + cy * 2.0 * v0 * kappa[j] * theta[j, dv, k]
            g[r, eps_grip] = -1.0
            bu[n_z + r], bl[n_z + r] = 1.0 - free, -INF
    row += n_f * n_p
    for j in range(n_p):
        # The acceleration rises (the brake released, the throttle applied) no faster than the
        # pedal logic lets the wheel force rise, per step in units of that step.
        r = row + j
        before = accel_now if j == 0 else x_free[j - 1, acc]
        for k in range(n_mv):
            g[r, k] = (theta[j, acc, k] - (0.0 if j == 0 else theta[j - 1, acc, k])) / rise_step
        g[r, eps_speed] = -1.0
        bu[n_z + r], bl[n_z + r] = 1.0 - (x_free[j, acc] - before) / rise_step, -INF
    return rows_that_can_bind(g, bu, bl, n_z, n_mv, 2 * n_c)


@njit(cache=True)
def rows_that_can_bind(g, bu, bl, n_z, n_mv, keep):  # type: ignore[no-untyped-def]
    """``(G, bu, bl)`` without the one-sided rows past the first ``keep`` that no move within its
    simple bounds can bring to their bound (``sum_k |G_rk| max|z_k| < bu_r``): far from the
    grip's limit most facets, and on a steady road most state rows. The QP is the same; DAQP's
    time grows with its rows."""
    n_general = g.shape[0]
    take = np.zeros(n_general, dtype=np.bool_)
    count = 0
    for r in range(n_general):
        if r >= keep and bl[n_z + r] <= -INF:
            reach = 0.0
            for k in range(n_mv):
                reach += abs(g[r, k]) * max(bu[k], -bl[k])
            if reach < bu[n_z + r]:
                continue
        take[r] = True
        count += 1
    g_out = np.empty((count, n_z))
    bu_out = np.empty(n_z + count)
    bl_out = np.empty(n_z + count)
    for k in range(n_z):
        bu_out[k], bl_out[k] = bu[k], bl[k]
    i = 0
    for r in range(n_general):
        if take[r]:
            for k in range(n_z):
                g_out[i, k] = g[r, k]
            bu_out[n_z + i], bl_out[n_z + i] = bu[n_z + r], bl[n_z + r]
            i += 1
    return g_out, bu_out, bl_out


class JointMPC:
    """The joint LPV-MPC, rebuilt at every step.

    Parameters
    ----------
    car
        Mass, yaw inertia and axle distances for the bicycle model.
    mpc
        The lateral half's settings (the E-MPC's: horizons, weights, steering limits, slack).
    joint
        The longitudinal half's weights and the coupling's constraints.
    limits
        The acceleration bounds, jerk and lags.
    """

    def __init__(self, car: BicycleParams, mpc: MPCSettings, joint: JointSettings, limits: JointLimits) -> None:
        self.car, self.settings, self.joint, self.lon = car, mpc, joint, limits
        s = mpc
        self.limits = steering_limits_of(car, s)
        n_p, n_c = s.horizon, s.control_horizon
        if joint.cost == "enhanced":  # eq. 25's decay
            self.w_out = s.beta ** -np.arange(1.0, n_p + 1)
            w_in = s.beta ** -np.arange(1.0, n_c + 1) if s.input_decay else np.full(n_c, 1.0 / s.beta)
        else:  # eq. 20's stages, all alike
            self.w_out, w_in = np.ones(n_p), np.ones(n_c)
        # The slacks' exact penalty scales with the stages' total weight: above the multipliers
        # of the softened rows, which grow with the cost (eq. 25's stages sum to about 1).
        scale = float(self.w_out.sum() / (s.beta ** -np.arange(1.0, n_p + 1)).sum())
        self._rho, self._rho_linear = s.rho * scale, s.rho_linear * scale
        self.r_accel = joint.r_jerk / s.sample_time_s**2  # per (m/s^2)^2 of increment
        self.r_w = np.concatenate([s.r_steer_rate * w_in, self.r_accel * w_in])
        self._terminal_scale = float(self.w_out[0]) if s.terminal_cost else 0.0
        self._car = np.array([car.mass_kg, car.yaw_inertia_kgm2, car.lf_m, car.lr_m])
        self._no_reference = np.zeros((0, 2))
        self.state_idx = np.array([LX.VY, LX.Y, LX.R], dtype=np.int64)
        # Facets every ``spacing`` around the whole circle, one at each stage's reference point:
        # a plan may leave the reference's direction far behind (all braking, no turning).
        n_facets = round(360.0 / joint.friction_facet_spacing_deg)
        self.facets = np.radians(joint.friction_facet_spacing_deg) * np.arange(n_facets)
        self.n_c = n_c
        self.n_z = 2 * n_c + 3
        self._accel_bounds = np.array([limits.accel_max_mps2, limits.decel_max_mps2])
        self._ax_scale = np.array(limits.grip_share)
        # The acceleration's largest rise a step (no rows without it).
        self._rise_step = limits.rise_jerk_mps3 * s.sample_time_s if limits.rise_jerk_mps3 > 0 else INF
        self._p_lon: dict[tuple[float, bool, float], np.ndarray] = {}
        self.reset()

    def longitudinal_cost_to_go(self, tau: float, timed: bool, mu: float = 1.0) -> np.ndarray:
        """The longitudinal block's Riccati cost-to-go (4 x 4) at the lag ``tau`` and the speed
        weight at friction ``mu`` (:meth:`speed_weight`, read at hundredths of mu): it depends on
        neither the speed nor the stiffnesses, so each is solved once."""
        mu = round(min(max(mu, 0.0), 1.0), 2)
        key = (tau, timed, mu)
        p = self._p_lon.get(key)
        if p is None:
            s = self.settings
            v = max(s.min_speed_mps, 1.0)
            a, b, _, _, _, n_l = joint_model(v, 1.0, 1.0, self._car, s.sample_time_s, True, s.steering_lag_s, tau)
            c = joint_outputs(a.shape[0], n_l, v)
            p = self._p_lon[key] = block_cost_to_go(
                a, b, n_l, 4, 1, c, self.stage_weights(v, timed, mu), 4, 2, self.r_accel
            )
        return p

    def reset(self) -> None:
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._last_age = 0

    def steer_bound(self, vx: float) -> float:
        """Eq. 23's bound, tightened by eq. 15 where it applies, at speed ``vx`` [rad]."""
        return self.limits.bound(vx)

    def accel_lag(self, a_prev: float) -> float:
        """The model's powertrain or brake lag, scheduled on the last command's sign [s]."""
        drive, brake = self.lon.accel_lag_s
        return drive if a_prev >= 0.0 else brake

    def speed_weight(self, mu: float) -> float:
        """The speed error's weight on a road of friction ``mu``: ``q_speed min(mu, 1)^p``
        (``joint.speed_weight_friction_power``). The speed loop is about a double integrator from
        the jerk, whose LQ bandwidth is ``(q / r)^(1/4)``: at ``p = 4`` it, and with it the
        accelerations the loop asks for, scale with the grip, and the path keeps its share of it."""
        return self.joint.q_speed * min(max(mu, 0.0), 1.0) ** self.joint.speed_weight_friction_power

    def stage_weights(self, vx: float, timed: bool, mu: float = 1.0) -> np.ndarray:
        """The weights of the six outputs at speed ``vx`` on a road of friction ``mu``: the E-MPC's
        four, the speed's (:meth:`speed_weight`) and the station's (only under a timed plan)."""
        q_station = self.joint.q_station if timed else 0.0
        return np.array((*lateral_stage_weights(self.settings, vx), self.speed_weight(mu), q_station))

    def build_qp(
        self,
        x: np.ndarray,
        u_prev: tuple[float, float],
        vx: float,
        cf: float,
        cr: float,
        kappa: np.ndarray,
        v_ref: np.ndarray,
        v_ref_now: float,
        station_error: float | None,
        accel: float,
        y_ref: np.ndarray | None,
        mu: float,
        disturbance: np.ndarray,
        d_accel: float,
    ) -> dict[str, object]:
        """The QP of one step: ``x`` the lateral state (the E-MPC's), ``v_ref`` the reference speed at
        the end of each interval (N_p) and ``v_ref_now`` now, ``station_error`` the station's error
        to a timed plan (None: no plan in time), ``accel`` the acceleration the model starts from."""
        s, j = self.settings, self.joint
        v0 = max(vx, s.min_speed_mps)
        ub = self.steer_bound(vx)
        beta_max = kinematic_sideslip_rad(ub, self.car.lf_m, self.car.lr_m)
        vy_max = v0 * math.tan(beta_max) if s.sideslip_state_bound else INF
        r_max = s.yaw_rate_friction_share * mu * GRAVITY_MPS2 / v0 if s.yaw_rate_friction_share > 0 else INF
        lateral_max = max(s.lateral_error_max_m, abs(float(x[LX.Y])))
        timed = station_error is not None
        tau = self.accel_lag(u_prev[1])
        h, f, g, bu, bl, pred_free, pred_move, next_state = assemble_joint_qp(
            np.asarray(x, dtype=float),
            0.0 if station_error is None else float(station_error),
            float(vx - v0),
            float(accel),
            float(u_prev[0]),
            float(u_prev[1]),
            np.asarray(kappa, dtype=float),
            np.asarray(v_ref, dtype=float),
            float(v_ref_now),
            j.speed_tolerance_mps,
            np.asarray(disturbance, dtype=float),
            float(d_accel),
            self._no_reference if y_ref is None else np.asarray(y_ref, dtype=float),
            float(v0),
            float(cf),
            float(cr),
            self._car,
            s.sample_time_s,
            s.discretisation == "zoh",
            s.steering_lag_s,
            tau,
            self.stage_weights(vx, timed, mu),
            self.w_out,
            self.r_w,
            self._terminal_scale,
            s.r_steer_rate,
            self.longitudinal_cost_to_go(tau, timed, mu),
            self._rho,
            self._rho_linear,
            s.slack_max,
            s.steer_step_max_rad,
            ub,
            self._accel_bounds,
            self.lon.jerk_max_mps3 * s.sample_time_s,
            self.state_idx,
            np.array([vy_max, lateral_max, r_max]),
            j.friction_margin * mu * GRAVITY_MPS2,
            self.facets,
            self._ax_scale,
            self._rise_step,
            j.plan_terminal,
        )
        return {"H": h, "f": f, "A": g, "bu": bu, "bl": bl, "pred_free": pred_free, "pred_move": pred_move,
                "next": next_state, "steer_bound": ub}  # fmt: skip

    def step(
        self,
        x: np.ndarray,
        u_prev: tuple[float, float],
        vx: float,
        cf: float,
        cr: float,
        kappa: np.ndarray,
        v_ref: np.ndarray,
        v_ref_now: float,
        station_error: float | None = None,
        accel: float = 0.0,
        y_ref: np.ndarray | None = None,
        mu: float = 1.0,
        disturbance: np.ndarray | None = None,
        d_accel: float = 0.0,
    ) -> JointStep:
        """One step (:meth:`build_qp`); never raises on a solver failure."""
        t0 = time.perf_counter()
        n_c = self.n_c
        d = np.zeros(2) if disturbance is None else disturbance
        qp = self.build_qp(x, u_prev, vx, cf, cr, kappa, v_ref, v_ref_now, station_error, accel, y_ref, mu, d, d_accel)
        h, f, g, bu, bl = (qp[k] for k in ("H", "f", "A", "bu", "bl"))
        sense = np.zeros(len(bu), dtype=np.int32)  # type: ignore[arg-type]
        res = solve_qp(h, f, g, bu, bl, sense)  # type: ignore[arg-type]
        status, fallback = res.status, not res.status.ok
        if fallback:
            # The softened rows follow the 2 N_c input rows: plan under the input bounds alone.
            bu[self.n_z + 2 * n_c :], bl[self.n_z + 2 * n_c :] = INF, -INF  # type: ignore[index]
            res = solve_qp(h, f, g, bu, bl, sense)  # type: ignore[arg-type]
        ub = float(qp["steer_bound"])  # type: ignore[arg-type]
        if res.status.ok:
            z = res.x
            moves = z[: 2 * n_c].copy()
            du_s, du_a = moves[:n_c], moves[n_c:]
            slack = float(max(z[2 * n_c], z[2 * n_c + 1], z[2 * n_c + 2]))
            self._last, self._last_age = (du_s, du_a), 0
        else:
            du_s, du_a = self._fallback(u_prev, ub)
            moves = np.concatenate((du_s, du_a))
            slack = float("nan")
        predicted = qp["pred_free"] + qp["pred_move"].dot(moves)  # type: ignore[attr-defined]
        nxt = qp["next"]
        return JointStep(
            float(u_prev[0] + du_s[0]),
            float(u_prev[1] + du_a[0]),
            du_s,
            du_a,
            status,
            fallback,
            slack,
            res.solve_time_s,
            time.perf_counter() - t0,
            res.iterations,
            predicted,
            ub,
            nxt[:, 0],  # type: ignore[index]
            nxt[:, 1:3],  # type: ignore[index]
            nxt[:, 3:5],  # type: ignore[index]
        )

    def _fallback(self, u_prev: tuple[float, float], bound: float) -> tuple[np.ndarray, np.ndarray]:
        """The last good sequences shifted by one step, within the current limits (the steering as
        the E-MPC's, :func:`~avctl.control.mpc.held_sequence`); without one, the steering held and
        the acceleration eased toward zero."""
        s, n_c = self.settings, self.n_c
        jerk_step = self.lon.jerk_max_mps3 * s.sample_time_s
        last_s, last_a = (None, None) if self._last is None else self._last
        if self._last is not None:
            self._last_age += 1
        du_s = held_sequence(last_s, self._last_age, n_c, s.steer_step_max_rad, u_prev[0], bound)
        du_a = np.zeros(n_c)
        if last_a is not None:
            rest = last_a[self._last_age :]
            du_a[: rest.size] = rest
        else:
            du_a[0] = -u_prev[1]
        du_a = np.clip(du_a, -jerk_step, jerk_step)
        du_a[0] = float(np.clip(u_prev[1] + du_a[0], -self.lon.decel_max_mps2, self.lon.accel_max_mps2) - u_prev[1])
        return du_s, du_a
