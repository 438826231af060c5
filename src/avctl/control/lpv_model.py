"""The LPV bicycle model of the lateral dynamics (eq. 7-8), discretised and augmented (eq. 21).

State ``x = [v_y, psi, r, y]`` (:class:`LX`), input the front road-wheel angle delta, output
``[y, psi]``. With PAPER.md's corrections to the printed matrices: ``a13`` carries its factor 2,
row 2 is ``psi_dot = r``, row 4 is ``y_dot = v_y + v_x psi``; ``c_f, c_r`` are per tyre (the model
carries ``2 c_f`` and ``2 c_r``); ``l_f`` (the paper's b) is the front distance.

In the controller the model runs in the path's Frenet frame: ``y`` is the cross-track error and
``psi`` the heading error, and the path's own turning enters as a known disturbance
``psi_dot = r - r_ref`` with ``r_ref = v_x kappa(s)`` (column ``E``). For a straight path this is
exactly the paper's model; on a path that turns through a full circle it stays a small-angle model.

Discretisation: exact zero-order hold by the matrix exponential of the augmented matrix
``[[A, B, E], [0, 0, 0]] Ts`` (the default), or the paper's forward Euler ``I + Ts A``, ``Ts B``,
which is unstable for the fast lateral modes at low speed (kept selectable to show it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
from numba import njit

from avctl.control.dense import put2


class LX(IntEnum):
    """Lateral model state indices."""

    VY = 0
    PSI = 1
    R = 2
    Y = 3
    DELTA = 4  # only with the steering-lag extension


N_X = 4
"""Number of model states; the output matrix C of eq. 8 picks ``[y, psi]``."""


@dataclass(frozen=True)
class BicycleParams:
    """What the LPV model needs of the car."""

    mass_kg: float
    yaw_inertia_kgm2: float
    lf_m: float
    """CG to front axle (the paper's b) [m]."""
    lr_m: float
    """CG to rear axle (the paper's a) [m]."""
    steer_lock_rad: float = math.inf
    """The car's geometric road-wheel lock [rad]; no steering bound goes beyond it."""


@njit(cache=True)
def continuous_matrices(vx, cf, cr, m, iz, lf, lr):  # type: ignore[no-untyped-def]
    """``A(rho), B(rho)`` of eq. 8 (corrected) and the reference-yaw-rate column ``E``.

    ``vx`` [m/s] > 0; ``cf, cr`` per-tyre cornering stiffnesses [N/rad]; mass [kg], yaw inertia
    [kg m^2], ``lf, lr`` the CG to front and rear axle distances [m].
    """
    a = np.zeros((N_X, N_X))
    a[LX.VY, LX.VY] = -2.0 * (cf + cr) / (m * vx)
    a[LX.VY, LX.R] = -vx - 2.0 * (lf * cf - lr * cr) / (m * vx)
    a[LX.PSI, LX.R] = 1.0
    a[LX.R, LX.VY] = -2.0 * (lf * cf - lr * cr) / (iz * vx)
    a[LX.R, LX.R] = -2.0 * (cf * lf**2 + cr * lr**2) / (iz * vx)
    a[LX.Y, LX.VY] = 1.0
    a[LX.Y, LX.PSI] = vx
    b = np.zeros((N_X, 1))
    b[LX.VY, 0] = 2.0 * cf / m
    b[LX.R, 0] = 2.0 * cf * lf / iz
    e = np.zeros((N_X, 1))
    e[LX.PSI, 0] = -1.0
    return a, b, e


@njit(cache=True)
def with_steering_lag(a, b, e, tau):  # type: ignore[no-untyped-def]
    """Append the steering actuator's first-order lag as a fifth state, ``delta_dot = (u - delta) / tau``.

    The bicycle's input column becomes the column of the new state; ``u`` (the command) drives only
    the lag. Ours, not the paper's: it lets the MPC predict with the road-wheel angle the car will
    really have (the paper's model takes the command as applied at once).
    """
    n = a.shape[0]
    a5 = np.zeros((n + 1, n + 1))
    put2(a5, a, 0, 0)
    put2(a5, b, 0, n)
    a5[n, n] = -1.0 / tau
    b5 = np.zeros((n + 1, 1))
    b5[n, 0] = 1.0 / tau
    e5 = np.zeros((n + 1, 1))
    put2(e5, e, 0, 0)
    return a5, b5, e5


def rate_limited_lag(tau_s: float, rate_max_rad_s: float, step_max_rad: float, ts: float) -> float:
    """The lag [s] of a rate-limited first-order steering actuator, as the MPC's model sees it.

    The actuator follows ``delta_dot = clip((u - delta) / tau, +-rate_max)``. Small steps see the lag
    ``tau``; a full step of the MPC's ``step_max`` is a ramp at the rate limit lasting
    ``T = min(step_max / rate_max, ts)``. While the MPC keeps stepping at that size the road-wheel
    angle ramps behind the staircase command, by ``tau + T / 2`` on average (the staircase's mean
    leads the ramp's foot by half a ramp), which is the lag a first-order model needs to follow
    that ramp. In small moves this model predicts the steering slower than it is, which detunes
    the controller: the short-sighted E-MPC closed around the unsaturated 0.05 s actuator at
    15 m/s has a dominant damping ratio of 0.54 with it, against 0.17 with the exact lag
    (``benchmarks/mpc_damping.py``; ``MPCSettings.steering_lag_model`` for when it is used).
    """
    return tau_s + 0.5 * min(step_max_rad / rate_max_rad_s, ts)


@njit(cache=True)
def expm_held(a, w):  # type: ignore[no-untyped-def]
    """The exponential of ``[[a, w], [0, 0]]`` (``a`` n x n, ``w`` n x k) by its blocks,
    ``(e^a, sum_k a^(k-1) w / k!)``: over a sample ``ts`` with ``a, w`` scaled by it, the
    discrete model of inputs held over the sample. Scaling and squaring with a 12-term Taylor
    series (scaled norm <= 0.5, truncation error < 1e-13 relative), on the top rows only: the
    bottom rows stay ``[0, I]``. Tested against scipy's."""
    n, k = a.shape[0], w.shape[1]
    norm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(a[i, j])
        for j in range(k):
            row += abs(w[i, j])
        norm = max(norm, row)
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    scale = 1.0 / 2.0**squarings
    phi, gam = np.eye(n), np.zeros((n, k))
    term_a, term_w = np.eye(n), np.zeros((n, k))  # the top rows of M^j / j!
    next_a, next_w = np.empty((n, n)), np.empty((n, k))
    for order in range(1, 13):
        for i in range(n):
            for j in range(n):
                s = 0.0
                for m in range(n):
                    s += term_a[i, m] * a[m, j]
                next_a[i, j] = s * scale / order
            for j in range(k):
                s = 0.0
                for m in range(n):
                    s += term_a[i, m] * w[m, j]
                next_w[i, j] = s * scale / order
        term_a, next_a = next_a, term_a
        term_w, next_w = next_w, term_w
        for i in range(n):
            for j in range(n):
                phi[i, j] += term_a[i, j]
            for j in range(k):
                gam[i, j] += term_w[i, j]
    for _ in range(squarings):  # [[F, G], [0, I]]^2 = [[F F, F G + G], [0, I]]
        for i in range(n):
            for j in range(n):
                s = 0.0
                for m in range(n):
                    s += phi[i, m] * phi[m, j]
                next_a[i, j] = s
            for j in range(k):
                s = 0.0
                for m in range(n):
                    s += phi[i, m] * gam[m, j]
                next_w[i, j] = s + gam[i, j]
        phi, next_a = next_a, phi
        gam, next_w = next_w, gam
    return phi, gam


@njit(cache=True)
def discretise(a, b, e, ts, zoh):  # type: ignore[no-untyped-def]
    """Discrete ``(Ad, Bd, Ed)`` over ``ts`` [s]: inputs held (``zoh``) or by forward Euler. ``b``
    and ``e`` may have several columns each."""
    n, nb, ne = a.shape[0], b.shape[1], e.shape[1]
    a_ts, w_ts = np.empty((n, n)), np.empty((n, nb + ne))
    for i in range(n):
        for j in range(n):
            a_ts[i, j] = a[i, j] * ts
        for j in range(nb):
            w_ts[i, j] = b[i, j] * ts
        for j in range(ne):
            w_ts[i, nb + j] = e[i, j] * ts
    if not zoh:
        for i in range(n):
            a_ts[i, i] += 1.0
        return a_ts, w_ts[:, :nb].copy(), w_ts[:, nb:].copy()
    phi, gam = expm_held(a_ts, w_ts)
    return phi, gam[:, :nb].copy(), gam[:, nb:].copy()


@njit(cache=True)
def scheduled_model(vx, cf, cr, m, iz, lf, lr, ts, zoh, lag):  # type: ignore[no-untyped-def]
    """The augmented discrete model ``(A, B, E, C)`` and the disturbance input ``G`` at one
    scheduling point (:func:`model_and_disturbance`), in one compiled call and
    one matrix exponential: the input's column and the disturbance's two are held together."""
    a, b, e = continuous_matrices(vx, cf, cr, m, iz, lf, lr)
    if lag > 0.0:
        a, b, e = with_steering_lag(a, b, e, lag)
    n = a.shape[0]
    held = np.zeros((n, 3))  # [B, a unit v_y_dot, a unit r_dot]
    for i in range(n):
        held[i, 0] = b[i, 0]
    held[LX.VY, 1] = 1.0
    held[LX.R, 2] = 1.0
    ad, held_d, ed = discretise(a, held, e, ts, zoh)
    a_aug, b_aug, e_aug, c = augment(ad, held_d[:, :1].copy(), ed)
    g = np.zeros((n + 1, 2))
    put2(g, held_d[:, 1:].copy(), 0, 0)
    return a_aug, b_aug, e_aug, c, g


@njit(cache=True)
def augment(ad, bd, ed):  # type: ignore[no-untyped-def]
    """Incremental form of eq. 21: ``xi = [x; u_prev]``, ``xi+ = A xi + B du + E r_ref``, ``Y = C xi``."""
    n = ad.shape[0]
    a = np.zeros((n + 1, n + 1))
    put2(a, ad, 0, 0)
    put2(a, bd, 0, n)
    a[n, n] = 1.0
    b = np.zeros((n + 1, 1))
    put2(b, bd, 0, 0)
    b[n, 0] = 1.0
    e = np.zeros((n + 1, 1))
    put2(e, ed, 0, 0)
    c = np.zeros((2, n + 1))
    c[0, LX.Y] = 1.0
    c[1, LX.PSI] = 1.0
    return a, b, e, c


def model_matrices(
    vx: float,
    cf: float,
    cr: float,
    car: BicycleParams,
    ts: float,
    method: Literal["zoh", "euler"] = "zoh",
    steering_lag_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The augmented discrete model (A, B, E, C) for a car at one scheduling point.

    With ``steering_lag_s > 0`` the state carries the road-wheel angle (:func:`with_steering_lag`).
    """
    return model_and_disturbance(vx, cf, cr, car, ts, method, steering_lag_s)[:4]


def model_and_disturbance(
    vx: float,
    cf: float,
    cr: float,
    car: BicycleParams,
    ts: float,
    method: Literal["zoh", "euler"] = "zoh",
    steering_lag_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`model_matrices` and ``G``: how a constant lateral and yaw acceleration
    ``d = [a_y, r_dot]`` [m/s^2, rad/s^2], added to ``v_y_dot`` and ``r_dot`` of eq. 8 and held over
    a sample, moves the augmented state, ``xi+ = A xi + B du + E r_ref + G d`` (G: (n + 1) x 2,
    discretised as the model is; :func:`scheduled_model`)."""
    return scheduled_model(
        vx, cf, cr, car.mass_kg, car.yaw_inertia_kgm2, car.lf_m, car.lr_m, ts, method == "zoh", steering_lag_s
    )
