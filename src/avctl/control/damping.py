"""The damping of the lateral MPC's nominal closed loop (what ``benchmarks/mpc_damping.py`` reports
over its grid, and what ``avctl tune`` keeps as a constraint).

Without active constraints the MPC is a linear state feedback, ``du_0 = -k xi``. Closing it around
the car's lateral model gives the closed-loop poles; the least damped of its lasting complex pairs
(``|z| >= SLOW_POLE``: the modes that do not halve within a step) says how oscillatory the loop is.
With the disturbance estimate on, its state is part of the loop
(:mod:`avctl.control.disturbance`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from avctl.control.disturbance import DisturbanceObserver
from avctl.control.lpv_model import LX, BicycleParams
from avctl.control.mpc import LateralMPC, MPCSettings

SLOW_POLE = 0.5
"""Complex poles at least this large (in the z-plane) count; faster ones halve within a step."""
SPEEDS = (1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
"""The operating range [m/s] the damping is the least over."""
STIFFNESS_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)
"""Cornering stiffness against nominal (the RLS tracks it, so the MPC's model has the same)."""
TYRE_MISMATCH = (0.6, 0.8, 1.25, 1.6)
"""The car's tyres against the model's, for :func:`mismatch_radius`."""
PAPER_SEDAN = BicycleParams(1575.0, 2875.0, 1.2, 1.6)
PAPER_SEDAN_STIFFNESS = (78600.0, 69700.0)
"""The paper sedan's front and rear cornering stiffness [N/rad]."""


def unconstrained(settings: MPCSettings, **changes: Any) -> MPCSettings:
    """The settings with every bound out of reach: the loop the unconstrained first move closes."""
    return dataclasses.replace(
        settings, **changes, steer_max_rad=10.0, steer_step_max_rad=10.0, sideslip_steer_bound=False,
        sideslip_state_bound=False, lateral_error_max_m=1e6,
    )  # fmt: skip


def feedback_gain(mpc: LateralMPC, n: int, vx: float, cf: float, cr: float) -> np.ndarray:
    """The unconstrained first move's gain, du_0 = -k [x; u_prev; d], by linearity (``d``, the
    disturbance estimate, only when the MPC has one)."""
    nc = mpc.settings.control_horizon
    n_d = 2 if mpc.settings.disturbance_time_constant_s > 0 else 0
    k = np.zeros(n + 1 + n_d)
    for i in range(n + 1 + n_d):
        z = np.zeros(n + 1 + n_d)
        z[i] = 1e-3
        d = z[n + 1 :] if n_d else None
        qp = mpc.build_qp(z[:n], z[n], vx, cf, cr, np.zeros(mpc.settings.horizon), disturbance=d)
        k[i] = np.linalg.solve(qp["H"][:nc, :nc], qp["f"][:nc])[0] / 1e-3
    return k


def loop_matrix(
    mpc: LateralMPC, plant: LateralMPC, vx: float, cf: float, cr: float, plant_scale: float = 1.0
) -> np.ndarray:
    """The closed loop's state matrix on ``[xi; d]``: the plant ``xi+ = A_p xi + B_p du`` (its tyres
    ``plant_scale`` x the model's), the MPC's move, and the estimate
    ``d+ = d + L G_s^-1 S (xi+ - A_m xi - B_m du - G_m d)``."""
    a_p, b_p, _, _ = plant.model(vx, cf * plant_scale, cr * plant_scale)
    k = feedback_gain(mpc, a_p.shape[0] - 1, vx, cf, cr)
    n = a_p.shape[0]
    if k.size == n:
        return a_p - b_p @ k[None, :]
    a_m, b_m, _, _, g_m = mpc.scheduled(vx, cf, cr)
    rows = [LX.VY, LX.R]
    gain = DisturbanceObserver(mpc.settings.disturbance_time_constant_s, mpc.settings.sample_time_s).gain
    est = gain * np.linalg.solve(g_m[rows], np.eye(n)[rows])  # L G_s^-1 S
    move = -k[None, :]  # du = move @ [xi; d]
    state = np.hstack([np.eye(n), np.zeros((n, 2))])
    xi_next = a_p @ state + b_p @ move
    predicted = a_m @ state + b_m @ move + g_m @ np.hstack([np.zeros((2, n)), np.eye(2)])
    d_next = np.hstack([np.zeros((2, n)), np.eye(2)]) + est @ (xi_next - predicted)
    return np.vstack([xi_next, d_next])


def damping_of(ev: np.ndarray, ts: float) -> tuple[float, float, float]:
    """(damping ratio of the least damped lasting complex pair, its frequency [Hz], spectral radius)
    of the poles ``ev``; 0 when unstable, 1 where none is complex."""
    radius = float(np.max(np.abs(ev)))
    # Every oscillatory mode that lasts: complex poles that lose less than half their size a step.
    pairs = ev[(ev.imag > 1e-9) & (np.abs(ev) >= SLOW_POLE)]
    if radius >= 1.0:
        return 0.0, 0.0, radius
    if pairs.size == 0:
        return 1.0, 0.0, radius
    s = np.log(pairs) / ts
    zeta = -s.real / np.abs(s)
    i = int(np.argmin(zeta))
    return float(zeta[i]), float(abs(s[i].imag) / (2 * np.pi)), radius


def least_damping(
    settings: MPCSettings,
    car: BicycleParams = PAPER_SEDAN,
    stiffness: tuple[float, float] = PAPER_SEDAN_STIFFNESS,
    plant_lag_s: float | None = None,
) -> tuple[float, dict[str, float]]:
    """The least damping ratio of the MPC's closed loop over :data:`SPEEDS` x
    :data:`STIFFNESS_SCALES`, around a plant whose steering lags ``plant_lag_s`` (default: the
    model's own), and where it is (speed [m/s], stiffness scale, frequency [Hz], spectral radius)."""
    mpc = LateralMPC(car, unconstrained(settings))
    plant = mpc if plant_lag_s is None else LateralMPC(car, unconstrained(settings, steering_lag_s=plant_lag_s))
    worst: tuple[float, dict[str, float]] = (2.0, {})
    for vx in SPEEDS:
        for scale in STIFFNESS_SCALES:
            ev = np.linalg.eigvals(loop_matrix(mpc, plant, vx, stiffness[0] * scale, stiffness[1] * scale))
            zeta, freq, radius = damping_of(ev, mpc.settings.sample_time_s)
            if zeta < worst[0]:
                worst = (zeta, {"speed_mps": vx, "stiffness_scale": scale, "freq_hz": round(freq, 3),
                                "spectral_radius": round(radius, 4)})  # fmt: skip
    return worst


def mismatch_radius(
    settings: MPCSettings,
    car: BicycleParams = PAPER_SEDAN,
    stiffness: tuple[float, float] = PAPER_SEDAN_STIFFNESS,
) -> float:
    """The largest closed-loop pole over :data:`SPEEDS` with the car's tyres :data:`TYRE_MISMATCH`
    x the model's, the disturbance estimate reading the difference as a push (< 1: stable)."""
    mpc = LateralMPC(car, unconstrained(settings))
    radius = 0.0
    for vx in SPEEDS:
        for scale in TYRE_MISMATCH:
            ev = np.linalg.eigvals(loop_matrix(mpc, mpc, vx, stiffness[0], stiffness[1], scale))
            radius = max(radius, float(np.max(np.abs(ev))))
    return radius
