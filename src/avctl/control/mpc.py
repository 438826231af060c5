"""The LPV-MPC steering controller: standard cost (eq. 20) or enhanced cost (eq. 25).

Every step the bicycle model (eq. 8; with ``steering_lag_s`` also the steering actuator's lag) is
rebuilt at the current speed and stiffness estimates, discretised (ZOH), put in incremental form
(eq. 21), condensed over the horizon and handed to DAQP as one dense QP in the input increments
``dU = [du_0 .. du_{Nc-1}]`` (and the slack ``eps`` for the enhanced cost). Increments beyond ``Nc``
are zero (the input is held).

Cost (``j`` = 1..Np stages, ``i`` = 1..Nc increments)::

    standard (eq. 20): sum_j ||Y_j - Yr_j||_Q^2 + sum_i ||du_i||_R^2
    enhanced (eq. 25): sum_j beta^-j ||Y_j - Yr_j||_Q^2 + sum_i beta^-i ||du_i||_R^2
                       + rho eps^2 + rho_linear eps

With ``terminal_cost`` (ours) both add ``w_Np xi_Np' P xi_Np``, where ``P`` solves the discrete
algebraic Riccati equation of the model at the current schedule (:func:`riccati_cost_to_go`).

Constraints: ``|du| <= du_max`` (eq. 22) and ``|u| <= min(u_max, eq. 15 bound)`` (eq. 23) are hard;
the state constraints (eq. 24: side slip ``|v_y| <= v_x tan(beta_max)`` from eq. 13, a lateral
error bound, and optionally a friction bound on the yaw rate) are hard for the standard cost and
softened by ``eps`` in ``[0, eps_max]`` for the enhanced one. ``rho_linear`` is ours: with the
quadratic penalty alone the slack turns positive as soon as a soft constraint becomes active, even
when it could hold exactly; the linear term (an exact penalty) keeps ``eps = 0`` whenever the hard
problem is feasible.

A failed solve never raises: the controller re-plans without the state constraints (eq. 24; the
input constraints alone are always feasible), and if that fails too falls back to the next move of
the last good sequence (clipped to the current limits), or holds the steering when it has none; the
step says so (``fallback``).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
from numba import njit

from avctl.control.dense import matmul, matvec, solve, transpose
from avctl.control.lpv_model import LX, BicycleParams, model_and_disturbance, scheduled_model
from avctl.control.qp import QPStatus, solve_qp
from avctl.control.stability import SteeringLimits, kinematic_sideslip_rad
from avctl.settings.control import MPCSettings
from avctl.vehicle.params import GRAVITY_MPS2

INF = 1e30
Q_FLOOR = 1e-9
"""A trace of identity in the terminal cost's Q keeps it definite."""


class MPCStep(NamedTuple):
    """One controller step's outcome (a named tuple: built every step, it costs less than a
    dataclass)."""

    steer_rad: float
    """Road-wheel angle to apply, u_prev + du_0 [rad]."""
    du_sequence: np.ndarray
    """The optimal increments [rad] (the fallback's, when it fell back)."""
    status: QPStatus
    fallback: bool
    """True when the QP failed: the move is the recovery QP's (no state constraints) or, if that
    failed too, the last good sequence's."""
    slack: float
    solve_time_s: float
    """Time inside the QP solver [s]."""
    step_time_s: float
    """Time of the whole step: model, discretisation, condensing, QP [s]."""
    iterations: int
    predicted: np.ndarray
    """Predicted outputs [y, psi] over the horizon (N_p x 2)."""
    steer_bound_rad: float
    """The steering bound that applied (eq. 23 tightened by eq. 15) [rad]."""
    next_free: np.ndarray
    """The model's next augmented state without a move, ``A xi + E r_ref + G d``."""
    next_move: np.ndarray
    """The next state's response to the move, ``B`` (so ``xi+ = next_free + B du_0``)."""
    disturbance_input: np.ndarray | None
    """The model's ``G`` (the next state's response to the disturbance), when one was given."""


REJOIN_HEADING_MAX_RAD = 0.5
"""The rejoining reference crosses toward the path at no more than this heading [rad]."""


def rejoin_reference(e_y: float, e_rate: float, vx: float, ts: float, n_p: int, accel: float) -> np.ndarray | None:
    """The ``[e_y, e_psi]`` reference (N_p x 2) at the end of each interval that closes the lateral
    error ``e_y`` [m], moving now at ``e_rate`` [m/s], toward the path at no more than
    ``sqrt(accel |e_y|)`` and ``vx tan(REJOIN_HEADING_MAX_RAD)``, its lateral speed changing by no
    more than ``accel`` [m/s^2]; None when the error is closed within a step (or ``accel`` is 0)."""
    if accel <= 0.0 or math.sqrt(accel * abs(e_y)) * ts >= abs(e_y):
        return None
    cap = vx * math.tan(REJOIN_HEADING_MAX_RAD)
    ref = np.zeros((n_p, 2))
    e, rate = e_y, e_rate
    for j in range(n_p):
        wanted = -math.copysign(min(math.sqrt(accel * abs(e)), cap), e)
        rate += min(max(wanted - rate, -accel * ts), accel * ts)
        step = rate * ts
        if e * (e + step) <= 0.0:  # back on the path: stay there
            e, rate = 0.0, 0.0
        else:
            e += step
        ref[j] = e, math.atan(rate / vx)  # de_y/dt = v_x e_psi: the heading of that lateral speed
    return ref


@njit(cache=True)
def input_response(a, b, n_p, n_c):  # type: ignore[no-untyped-def]
    """``Theta`` (N_p x n x N_c): the stacked states' response to the moves,
    ``xi_j = ... + sum_{i < min(j, N_c)} A^(j-1-i) B du_i`` for j = 1..N_p."""
    n = a.shape[0]
    powers_b = np.empty((n_p, n))  # A^k B, k = 0..N_p-1
    for r in range(n):
        powers_b[0, r] = b[r, 0]
    for k in range(1, n_p):
        for r in range(n):
            s = 0.0
            for m in range(n):
                s += a[r, m] * powers_b[k - 1, m]
            powers_b[k, r] = s
    theta = np.zeros((n_p, n, n_c))
    for j in range(n_p):
        for i in range(min(j + 1, n_c)):
            for r in range(n):
                theta[j, r, i] = powers_b[j - i, r]
    return theta


@njit(cache=True)
def free_states(a, e, xi0, r_ref, g_dist):  # type: ignore[no-untyped-def]
    """The states with no move (N_p x n): ``xi_(j+1) = A xi_j + E r_ref_j + G d`` from ``xi0``, the
    estimated disturbance's drive ``G d`` held over the horizon."""
    n_p, n = r_ref.shape[0], a.shape[0]
    x = np.empty((n_p, n))
    for j in range(n_p):
        for r in range(n):
            s = e[r, 0] * r_ref[j] + g_dist[r]
            for m in range(n):
                s += a[r, m] * (xi0[m] if j == 0 else x[j - 1, m])
            x[j, r] = s
    return x


@njit(cache=True)
def outputs_of(c, x_free, theta):  # type: ignore[no-untyped-def]
    """The cost's outputs with no move (N_p x outputs) and their response to the moves ``gamma``
    (N_p x outputs x N_c)."""
    n_p, n, n_c = theta.shape
    n_out = c.shape[0]
    y_free = np.zeros((n_p, n_out))
    gamma = np.zeros((n_p, n_out, n_c))
    for j in range(n_p):
        for o in range(n_out):
            for r in range(n):
                if c[o, r] != 0.0:
                    y_free[j, o] += c[o, r] * x_free[j, r]
                    for k in range(n_c):
                        gamma[j, o, k] += c[o, r] * theta[j, r, k]
    return y_free, gamma


@njit(cache=True)
def cost_terms(y_free, y_ref, gamma, theta, x_free, q_stack, r_w, p_terminal, xi_terminal, n_z):  # type: ignore[no-untyped-def]
    """Hessian and gradient of the tracking cost (eq. 20/25: weighted output errors and moves)
    plus the terminal cost ``(xi_N - xi_ss)' P (xi_N - xi_ss)``, P already weighted."""
    n_p, n_out, n_c = gamma.shape
    h = np.zeros((n_z, n_z))
    f = np.zeros(n_z)
    for j in range(n_p):
        for o in range(n_out):
            w = q_stack[j, o]
            err = y_free[j, o] - y_ref[j, o]
            for k in range(n_c):
                f[k] += 2.0 * w * gamma[j, o, k] * err
                for m in range(n_c):
                    h[k, m] += 2.0 * w * gamma[j, o, k] * gamma[j, o, m]
    for k in range(n_c):
        h[k, k] += 2.0 * r_w[k]
    theta_n = theta[n_p - 1]
    pt = matmul(p_terminal, theta_n)
    h_terminal = matmul(transpose(theta_n), pt)
    f_terminal = matvec(transpose(pt), x_free[n_p - 1] - xi_terminal)
    for k in range(n_c):
        f[k] += 2.0 * f_terminal[k]
        for m in range(n_c):
            h[k, m] += 2.0 * h_terminal[k, m]
    return h, f


@njit(cache=True)
def constraint_rows(x_free, theta, u_prev, n_c, n_z, enhanced, slack_max, du_max, u_lim, state_idx, state_lim):  # type: ignore[no-untyped-def]
    """The QP's rows (G, bu, bl): first the simple bounds of z, then N_c input rows (eq. 23), then
    the state rows (eq. 24: v_y and y per stage; twice, one per side, when softened by eps)."""
    n_p = x_free.shape[0]
    n_con = state_idx.shape[0]
    n_state = n_con * n_p
    n_general = n_c + (2 * n_state if enhanced else n_state)
    g = np.zeros((n_general, n_z))
    bu = np.empty(n_z + n_general)
    bl = np.empty(n_z + n_general)
    for k in range(n_c):
        bu[k], bl[k] = du_max, -du_max
    if enhanced:
        bu[n_c] = slack_max
        bl[n_c] = 0.0
    # Input rows: u_prev + sum_{i<=k} du_i within +-u_lim[k] (eq. 23).
    for k in range(n_c):
        for i in range(k + 1):
            g[k, i] = 1.0
        bu[n_z + k] = u_lim[k] - u_prev
        bl[n_z + k] = -u_lim[k] - u_prev
    for j in range(n_p):
        for q in range(n_con):
            state = state_idx[q]
            limit = state_lim[q]
            r = n_c + n_con * j + q
            free = x_free[j, state]
            if limit >= INF:  # a bound switched off: an empty row, always satisfied
                bu[n_z + r], bl[n_z + r] = INF, -INF
                if enhanced:
                    bu[n_z + r + n_state], bl[n_z + r + n_state] = INF, -INF
                continue
            for k in range(n_c):
                g[r, k] = theta[j, state, k]
            if enhanced:
                # Softened rows in units of their own bound, |x| / limit <= 1 + eps: one slack
                # serves speeds, metres and radians alike.
                r2 = r + n_state
                for k in range(n_c):
                    g[r, k] /= limit
                    g[r2, k] = -g[r, k]
                g[r, n_c] = -1.0
                bu[n_z + r] = 1.0 - free / limit
                bl[n_z + r] = -INF
                g[r2, n_c] = -1.0
                bu[n_z + r2] = 1.0 + free / limit
                bl[n_z + r2] = -INF
            else:
                bu[n_z + r] = limit - free
                bl[n_z + r] = -limit - free
    return g, bu, bl


@njit(cache=True)
def riccati_cost_to_go(a, b, q, r):  # type: ignore[no-untyped-def]
    """The stabilising solution P of ``P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA`` (scalar input).

    By the structure-preserving doubling algorithm (Chu et al. 2004): ``A_k``, ``G_k = B R^-1 B'``
    and ``H_k -> P`` double the horizon they sum over at each iteration,
    ``A+ = A W A``, ``G+ = G + A W G A'``, ``H+ = H + A' H W A`` with ``W = (I + G H)^-1``.
    The doubling converges quadratically: once an iteration adds less than 1e-6 of ``H``, what
    the next would add is of order 1e-12 of it, and the loop stops there.
    """
    n = a.shape[0]
    ak = a.copy()
    gk = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            gk[i, j] = b[i, 0] * b[j, 0] / r
    hk = q.copy()
    ig = np.empty((n, n))
    rhs = np.empty((n, 2 * n))
    for _ in range(60):
        # [W A, W G] from one factorisation of I + G H.
        for i in range(n):
            for j in range(n):
                s = 1.0 if i == j else 0.0
                for k in range(n):
                    s += gk[i, k] * hk[k, j]
                ig[i, j] = s
                rhs[i, j] = ak[i, j]
                rhs[i, n + j] = gk[i, j]
        wx = solve(ig, rhs)
        a_next = np.zeros((n, n))
        hw = np.zeros((n, n))  # H W A
        awg = np.zeros((n, n))  # A W G
        for i in range(n):
            for k in range(n):
                aik, hik = ak[i, k], hk[i, k]
                for j in range(n):
                    a_next[i, j] += aik * wx[k, j]
                    hw[i, j] += hik * wx[k, j]
                    awg[i, j] += aik * wx[k, n + j]
        change, size = 0.0, 0.0
        for i in range(n):
            for j in range(i, n):
                h_grow, g_grow = 0.0, 0.0
                for k in range(n):
                    h_grow += ak[k, i] * hw[k, j]  # (A' H W A)_ij
                    g_grow += awg[i, k] * ak[j, k]  # (A W G A')_ij
                h_new = hk[i, j] + h_grow
                change = max(change, abs(h_grow))
                size = max(size, abs(h_new))
                hk[i, j] = hk[j, i] = h_new
                gk[i, j] = gk[j, i] = gk[i, j] + g_grow
        ak = a_next
        if change <= 1e-6 * max(size, 1e-300):
            break
    return hk


@njit(cache=True)
def steady_responses(a, drives):  # type: ignore[no-untyped-def]
    """The augmented model's steady states on the path (``e_y = 0``) under constant drives per
    step (the columns of ``drives``, (n + 1) x k), one row each: solves ``x = A_d x + B_d u + drive``
    for the states but ``e_y`` and the held input ``u`` (``A_d``, ``B_d`` the blocks of ``a``)."""
    n, k = a.shape[0] - 1, drives.shape[1]
    lhs = np.empty((n, n))
    rhs = np.empty((n, k))
    for i in range(n):
        for j in range(n):
            lhs[i, j] = (1.0 if i == j else 0.0) - a[i, j]
        lhs[i, LX.Y] = -a[i, n]  # e_y's column carries the unknown input instead
        for col in range(k):
            rhs[i, col] = drives[i, col]
    z = solve(lhs, rhs)
    out = np.zeros((k, n + 1))
    for col in range(k):
        for i in range(n):
            out[col, i] = z[i, col]
        out[col, n] = z[LX.Y, col]
        out[col, LX.Y] = 0.0
    return out


@njit(cache=True)
def steady_cornering(a, drive):  # type: ignore[no-untyped-def]
    """The augmented model's steady state on the path under one constant drive per step,
    ``drive = E_d r_ref + G d`` (a constant path yaw rate, an estimated disturbance): the target
    that keeps the cost from pulling a car in a bend toward straight driving, or one leaning into
    a crosswind toward the steering that holds no wind (:func:`steady_responses`)."""
    drives = np.empty((drive.shape[0], 1))
    for i in range(drive.shape[0]):
        drives[i, 0] = drive[i]
    return steady_responses(a, drives)[0]


@njit(cache=True)
def steady_states(a, e, r_ref, g_dist):  # type: ignore[no-untyped-def]
    """:func:`steady_cornering` at each stage's path yaw rate ``r_ref[j]`` under the held
    disturbance drive ``g_dist`` (N_p x n): the target of each stage (offset-free MPC's target
    calculation). The steady state is linear in the drive: two solves serve every stage."""
    n = a.shape[0]
    drives = np.empty((n, 2))
    for i in range(n):
        drives[i, 0] = e[i, 0]
        drives[i, 1] = g_dist[i]
    per_yaw_rate, pushed = steady_responses(a, drives)
    out = np.empty((r_ref.shape[0], n))
    for j in range(r_ref.shape[0]):
        for i in range(n):
            out[j, i] = r_ref[j] * per_yaw_rate[i] + pushed[i]
    return out


@njit(cache=True)
def cost_output_matrix(n, vx):  # type: ignore[no-untyped-def]
    """The outputs the cost weighs, rows of the augmented state (n): eq. 8's ``[e_y, e_psi]``, the
    yaw rate and the cross-track rate ``v_y + v_x e_psi`` at speed ``vx``."""
    c = np.zeros((4, n))
    c[0, LX.Y] = 1.0
    c[1, LX.PSI] = 1.0
    c[2, LX.R] = 1.0
    c[3, LX.VY] = 1.0
    c[3, LX.PSI] = vx
    return c


@njit(cache=True)
def output_weight_matrix(c, weights, floor):  # type: ignore[no-untyped-def]
    """``Q = C' diag(weights) C + floor I`` on the state (the floor keeps it definite)."""
    n = c.shape[1]
    q = np.zeros((n, n))
    for o in range(c.shape[0]):
        for i in range(n):
            for k in range(n):
                q[i, k] += c[o, i] * weights[o] * c[o, k]
    for i in range(n):
        q[i, i] += floor
    return q


@njit(cache=True)
def assemble_qp(  # type: ignore[no-untyped-def]
    x,
    u_prev,
    r_ref,
    dist,
    y_ref,
    v_sched,
    cf,
    cr,
    car,
    ts,
    zoh,
    lag,
    weights,
    w_out,
    r_w,
    terminal_scale,
    r_steer,
    enhanced,
    rho,
    rho_lin,
    slack_max,
    du_max,
    steer_bound,
    state_idx,
    state_lim,
):
    """One step's QP (H, f, G, bu, bl) in one compiled call: the augmented model at the schedule
    ``(v_sched, cf, cr)`` (:func:`~avctl.control.lpv_model.scheduled_model`, ``car`` = mass, yaw
    inertia, l_f, l_r), the targets, the terminal weight, the condensing and the rows.

    Variables ``z = [dU; eps]`` (eps only when ``enhanced``, weighed by ``rho`` eps^2 +
    ``rho_lin`` eps). ``dist`` is the estimated ``[a_y, r_dot]`` (zeros: none); ``y_ref`` an
    ``[e_y, e_psi]`` reference per stage (no rows: stay on the path); ``weights`` the stage
    weights of the cost's outputs, ``w_out`` their decay per stage; ``terminal_scale`` times the
    Riccati cost-to-go weighs the last state (0: no terminal cost). Returns also the free
    ``[e_y, e_psi]`` (N_p x 2) and their response to the moves (2 N_p x N_c, stage-major) for
    the prediction a step reports, and for the
    disturbance estimate the columns ``[A xi + E r_ref_0 + G d, B, G]`` of the next state.
    """
    a, b, e, _, g_all = scheduled_model(v_sched, cf, cr, car[0], car[1], car[2], car[3], ts, zoh, lag)
    n, n_p, n_c = a.shape[0], r_ref.shape[0], r_w.shape[0]
    xi0 = np.empty(n)
    for i in range(n - 1):
        xi0[i] = x[i]
    xi0[n - 1] = u_prev
    # Input bound (eq. 23 with eq. 15), relaxed along the horizon when u_prev is already outside
    # it (the bound shrank with speed): du_max per step brings it back, so the QP stays feasible.
    u_lim = np.empty(n_c)
    for k in range(n_c):
        u_lim[k] = max(steer_bound, abs(u_prev) - du_max * (k + 1))
    g_dist = matvec(g_all, dist)
    c = cost_output_matrix(n, v_sched)
    # Each stage's steady state on the path, under its path yaw rate and the estimated push: a car
    # in a steady bend or crosswind holds a heading error (minus its side slip), which the heading
    # weight is not to fight; the last one is the terminal cost's target.
    targets = steady_states(a, e, r_ref, g_dist)
    y_ref_all = np.zeros((n_p, 4))
    for j in range(n_p):
        y_ref_all[j, 1] = targets[j, LX.PSI]
        y_ref_all[j, 2] = r_ref[j]  # the path's yaw rate at the middle of interval j (stage j + 1 ends it)
    xi_terminal = targets[n_p - 1].copy()
    if y_ref.shape[0] > 0:
        for j in range(n_p):
            y_ref_all[j, 0] = y_ref[j, 0]
            y_ref_all[j, 1] += y_ref[j, 1]
            y_ref_all[j, 3] = v_sched * math.tan(y_ref[j, 1])
        xi_terminal[LX.Y] += y_ref[n_p - 1, 0]  # the terminal cost pulls toward where the reference ends
    p_terminal = np.zeros((n, n))
    if terminal_scale > 0.0:
        p_terminal = riccati_cost_to_go(a, b, output_weight_matrix(c, weights, Q_FLOOR), r_steer)
        for i in range(n):
            for k in range(n):
                p_terminal[i, k] *= terminal_scale
    theta = input_response(a, b, n_p, n_c)
    x_free = free_states(a, e, xi0, r_ref, g_dist)
    y_free, gamma = outputs_of(c, x_free, theta)
    q_stack = np.empty((n_p, 4))
    for j in range(n_p):
        for o in range(4):
            q_stack[j, o] = w_out[j] * weights[o]
    n_z = n_c + (1 if enhanced else 0)
    h, f = cost_terms(y_free, y_ref_all, gamma, theta, x_free, q_stack, r_w, p_terminal, xi_terminal, n_z)
    if enhanced:
        h[n_c, n_c] = 2.0 * rho
        f[n_c] = rho_lin
    g, bu, bl = constraint_rows(
        x_free, theta, u_prev, n_c, n_z, enhanced, slack_max, du_max, u_lim, state_idx, state_lim
    )
    # The reported prediction's pieces, [e_y, e_psi] per stage: free, and per move (2 N_p x N_c).
    y_track = np.empty((n_p, 2))
    gamma_track = np.empty((2 * n_p, n_c))
    for j in range(n_p):
        for o in range(2):
            y_track[j, o] = y_free[j, o]
            for k in range(n_c):
                gamma_track[2 * j + o, k] = gamma[j, o, k]
    next_state = np.empty((n, 4))
    ax = matvec(a, xi0)
    for r in range(n):
        next_state[r, 0] = ax[r] + e[r, 0] * r_ref[0] + g_dist[r]
        next_state[r, 1] = b[r, 0]
        next_state[r, 2] = g_all[r, 0]
        next_state[r, 3] = g_all[r, 1]
    return h, f, g, bu, bl, y_track, gamma_track, next_state


class LateralMPC:
    """The LPV-MPC of the paper, rebuilt at every step.

    Parameters
    ----------
    car
        Mass, yaw inertia and axle distances for the bicycle model.
    settings
        Horizons, weights, limits and cost.
    """

    def __init__(self, car: BicycleParams, settings: MPCSettings | None = None) -> None:
        self.car = car
        self.settings = s = settings or MPCSettings()
        self.limits = steering_limits_of(car, s)
        n_p, n_c = s.horizon, s.control_horizon
        enhanced = s.cost == "enhanced"
        self.n_z = n_c + (1 if enhanced else 0)
        # Stage weights: beta^-j on outputs (j = 1..Np) and increments (i = 1..Nc).
        w_out = s.beta ** -np.arange(1.0, n_p + 1) if enhanced else np.ones(n_p)
        w_in = s.beta ** -np.arange(1.0, n_c + 1) if enhanced else np.ones(n_c)
        if enhanced and not s.input_decay:
            w_in = np.full(n_c, w_in[0])
        self.w_out, self.w_in = w_out, w_in
        self.r_w = s.r_steer_rate * w_in
        w_terminal = float(w_out[-1] if s.terminal_weight == "last-stage" else w_out[0])
        self._terminal_scale = w_terminal if s.terminal_cost else 0.0
        self._car = np.array([car.mass_kg, car.yaw_inertia_kgm2, car.lf_m, car.lr_m])
        self._no_reference = np.zeros((0, 2))
        self._no_disturbance = np.zeros(2)
        # Constraint layout: N_c rows on u, then the state rows (v_y and y at each stage).
        self.state_idx = np.array([LX.VY, LX.Y, LX.R], dtype=np.int64)  # eq. 24's constrained states
        n_state_rows = len(self.state_idx) * n_p
        self.n_general = n_c + (2 * n_state_rows if enhanced else n_state_rows)
        self.sense = np.zeros(self.n_z + self.n_general, dtype=np.int32)
        self.reset()

    def reset(self) -> None:
        self._last_seq: np.ndarray | None = None
        self._last_age = 0

    # ---- the pieces, exposed for tests ---------------------------------------------------------

    def steer_bound(self, vx: float) -> float:
        """Eq. 23's bound, tightened by eq. 15 where it applies, at speed ``vx`` [rad]."""
        return self.limits.bound(vx)

    def model(self, vx: float, cf: float, cr: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The augmented discrete model (A, B, E, C) at this speed and these stiffnesses."""
        return self.scheduled(vx, cf, cr)[:4]  # type: ignore[return-value]

    def scheduled(self, vx: float, cf: float, cr: float) -> tuple[np.ndarray, ...]:
        """``(A, B, E, C, G)``: the model and the disturbance input at this schedule
        (:func:`~avctl.control.lpv_model.model_and_disturbance`)."""
        s = self.settings
        return model_and_disturbance(
            max(vx, s.min_speed_mps), cf, cr, self.car, s.sample_time_s, s.discretisation, s.steering_lag_s
        )

    def build_qp(
        self,
        x: np.ndarray,
        u_prev: float,
        vx: float,
        cf: float,
        cr: float,
        r_ref: np.ndarray,
        y_ref: np.ndarray | None = None,
        mu: float = 1.0,
        disturbance: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The QP data for one step (``H, f, A, bu, bl``: see :func:`avctl.control.qp.solve_qp`), the
        free ``[e_y, e_psi]`` (``y_free``, N_p x 2) and their response to the moves (``gamma``,
        2 N_p x N_c, stage-major); ``disturbance`` is an estimated ``[a_y, r_dot]`` held over the
        horizon (offset-free MPC)."""
        s = self.settings
        car = self.car
        v_sched = max(vx, s.min_speed_mps)
        ub = self.steer_bound(vx)
        # Eq. 13 on the model's v_y: the kinematic side slip of the steering bound (eq. 14), which
        # is beta_max where eq. 15 sets the bound, and the slip of a tight turn at low speed.
        beta_max = kinematic_sideslip_rad(ub, car.lf_m, car.lr_m)
        vy_max = v_sched * math.tan(beta_max) if s.sideslip_state_bound else INF
        # Friction bound on the yaw rate, r <= share mu g / v_x (steady cornering at the friction
        # limit): keeps the linear model's plan within what the tyres can deliver.
        r_max = s.yaw_rate_friction_share * mu * GRAVITY_MPS2 / v_sched if s.yaw_rate_friction_share > 0 else INF
        # A car already farther off than the lateral bound is not driven back inside it at any cost
        # (measured: 1.5 m off at 25 m/s, the soft bound swung the car into a spin); the bound
        # widens to where it is, and the rejoining reference brings it back.
        lateral_max = max(s.lateral_error_max_m, abs(float(x[LX.Y])))
        h, f, g, bu, bl, y_track, gamma_track, next_state = assemble_qp(
            np.asarray(x, dtype=float),
            float(u_prev),
            np.asarray(r_ref, dtype=float),
            self._no_disturbance if disturbance is None else np.asarray(disturbance, dtype=float),
            self._no_reference if y_ref is None else np.asarray(y_ref, dtype=float),
            float(v_sched),
            float(cf),
            float(cr),
            self._car,
            s.sample_time_s,
            s.discretisation == "zoh",
            s.steering_lag_s,
            self.stage_weights(vx),
            self.w_out,
            self.r_w,
            self._terminal_scale,
            s.r_steer_rate,
            s.cost == "enhanced",
            s.rho,
            s.rho_linear,
            s.slack_max,
            s.steer_step_max_rad,
            ub,
            self.state_idx,
            np.array([vy_max, lateral_max, r_max]),
        )
        return {
            "H": h,
            "f": f,
            "A": g,
            "bu": bu,
            "bl": bl,
            "y_free": y_track,
            "gamma": gamma_track,
            "steer_bound": ub,
            "next_free": next_state[:, 0],
            "next_move": next_state[:, 1],
            "disturbance_input": None if disturbance is None else next_state[:, 2:],
        }

    def stage_weights(self, vx: float) -> np.ndarray:
        """The diagonal weights on the cost's outputs at speed ``vx`` (:func:`lateral_stage_weights`)."""
        return np.array(lateral_stage_weights(self.settings, vx))

    # ---- the step ------------------------------------------------------------------------------

    def step(
        self,
        x: np.ndarray,
        u_prev: float,
        vx: float,
        cf: float,
        cr: float,
        r_ref: np.ndarray,
        y_ref: np.ndarray | None = None,
        mu: float = 1.0,
        disturbance: np.ndarray | None = None,
    ) -> MPCStep:
        """One MPC step from the Frenet-frame state ``x = [v_y, e_psi, r, e_y]`` (and the measured
        road-wheel angle as a fifth entry when the model carries the steering lag) and last input.

        ``r_ref`` holds the path's yaw rate ``v_x kappa`` at the N_p stations ahead [rad/s];
        ``y_ref`` an optional output reference (N_p x 2), zero (stay on the path) by default;
        ``disturbance`` an estimated ``[a_y, r_dot]`` [m/s^2, rad/s^2] the model adds to eq. 8.
        """
        t0 = time.perf_counter()
        s = self.settings
        n_c = s.control_horizon
        qp = self.build_qp(x, u_prev, vx, cf, cr, r_ref, y_ref, mu, disturbance)
        res = solve_qp(qp["H"], qp["f"], qp["A"], qp["bu"], qp["bl"], self.sense)
        status, fallback = res.status, not res.status.ok
        if fallback:
            # Infeasible, most often because the car already is outside a state constraint (eq. 24)
            # that the steering's rate limit cannot bring it back inside at once: plan under the
            # input constraints alone (always feasible) rather than replay an old plan open loop.
            # The state rows follow the n_c input rows among the general constraints.
            qp["bu"][self.n_z + n_c :], qp["bl"][self.n_z + n_c :] = INF, -INF
            res = solve_qp(qp["H"], qp["f"], qp["A"], qp["bu"], qp["bl"], self.sense)
        ub = float(qp["steer_bound"])
        if res.status.ok:
            du = res.x[:n_c].copy()
            slack = float(res.x[n_c]) if s.cost == "enhanced" else 0.0
            self._last_seq, self._last_age = du, 0
        else:
            du = self._fallback_sequence(u_prev, ub)
            slack = float("nan")
        steer = float(u_prev + du[0])
        predicted = qp["y_free"] + (qp["gamma"] @ du).reshape(-1, 2)
        return MPCStep(
            steer,
            du,
            status,
            fallback,
            slack,
            res.solve_time_s,
            time.perf_counter() - t0,
            res.iterations,
            predicted,
            ub,
            qp["next_free"],
            qp["next_move"],
            qp["disturbance_input"],
        )

    def _fallback_sequence(self, u_prev: float, bound: float) -> np.ndarray:
        """The last good sequence shifted by one step, limited (:func:`held_sequence`)."""
        s = self.settings
        if self._last_seq is not None:
            self._last_age += 1
        return held_sequence(self._last_seq, self._last_age, s.control_horizon, s.steer_step_max_rad, u_prev, bound)


def held_sequence(
    last: np.ndarray | None, age: int, n_c: int, step_max: float, u_prev: float, bound: float
) -> np.ndarray:
    """The increments of a failed step: the last good sequence ``age`` steps on (zero increments
    once it runs out, or without one), each within ``step_max``, and the first keeping the input
    within ``bound`` (moving toward it by at most one step)."""
    du = np.zeros(n_c)
    if last is not None:
        rest = last[age:]
        du[: rest.size] = rest
    du = np.clip(du, -step_max, step_max)
    u0 = u_prev + du[0]
    if abs(u0) > bound:
        du[0] = float(np.clip(np.sign(u0) * bound - u_prev, -step_max, step_max))
    return du


def steering_limits_of(car: BicycleParams, s: MPCSettings) -> SteeringLimits:
    """The steering bound and step of the MPC's settings on the bicycle model's car."""
    return SteeringLimits(
        car.lf_m, car.lr_m, s.steer_max_rad, car.steer_lock_rad, s.sideslip_steer_bound,
        s.sideslip_free_lateral_accel_mps2, s.steer_step_max_rad,
    )  # fmt: skip


def lateral_stage_weights(s: MPCSettings, vx: float) -> tuple[float, float, float, float]:
    """The diagonal weights on the cost's outputs ``[e_y, e_psi, r - r_ref, de_y/dt]`` at speed ``vx``,
    the heading's scheduled with speed (``heading_weight_speed_mps``)."""
    q_heading = s.q_heading
    if s.heading_weight_speed_mps > 0:
        q_heading *= 1.0 + (max(vx, s.min_speed_mps) / s.heading_weight_speed_mps) ** 2
    return s.q_lateral, q_heading, s.q_yaw_rate, s.q_cross_track_rate
