"""Electric motor and single-gear transmission (eq. 2-3).

The motor delivers ``throttle x T_max(omega_m)``: a torque limit below base speed, constant power
above it (500 N m to 200 rad/s, then 100 kW to 600 rad/s [code]), nothing beyond the top speed.
The motor turns at ``k_g`` times the mean speed of the driven wheels (open differential) and its
torque, times ``k_g``, is split equally between them. We write the gear relation physically
(``omega_motor = k_g omega_wheel``); the paper's eq. 3 writes it the other way round.
"""

from __future__ import annotations

from numba import njit

TOP_SPEED_FADE = 0.02
"""Fraction of the motor's top speed over which its torque fades to zero (keeps f smooth) [-]."""


@njit(cache=True)
def motor_torque_limit(omega_m: float, t_max: float, p_max: float, omega_max: float) -> float:
    """Available motor torque [N m] at motor speed ``omega_m`` [rad/s] (either direction)."""
    w = abs(omega_m)
    t = t_max if w * t_max <= p_max else p_max / w
    fade_start = omega_max * (1.0 - TOP_SPEED_FADE)
    if w > fade_start:
        t *= max(0.0, (omega_max - w) / (omega_max - fade_start))
    return t


@njit(cache=True)
def battery_current(t_e: float, omega_m: float, u_b: float, eta: float) -> float:
    """Battery current of eq. 2 [A]: ``I_b = T_e omega / (u_b eta^k)``, k = 1 when motoring."""
    p = t_e * omega_m
    return p / (u_b * eta) if p >= 0.0 else p / u_b
