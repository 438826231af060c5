"""Friction brakes (eq. 6) with a front/rear split and a simple anti-lock limiter."""

from __future__ import annotations

import math

from numba import njit

MPA_TO_PA = 1.0e6


def brake_torque_per_pa(friction: float, bore_m: float, pad_radius_m: float) -> float:
    """Eq. 6 divided by pressure: ``T_b / P = f_b pi B_a^2 R_m / 2`` [N m / Pa] for one wheel."""
    return friction * math.pi * bore_m**2 * pad_radius_m / 2.0


@njit(cache=True)
def abs_factor(kappa: float, mu: float, slip_start: float, slip_full: float) -> float:
    """Share of the brake torque ABS lets through at braking slip ``kappa`` (< 0 when braking) on
    a road of ``mu``; traction control passes the drive slip negated, for the drive's share.

    1 below ``mu slip_start``, falling linearly to 0 at ``mu slip_full``: the wheel settles near
    the slip where the Magic Formula peaks, as a real ABS's cycling does on average. The two slips
    are a dry road's; the tyre's peak slip is proportional to mu (its stiffness stays, its peak
    scales: :func:`~avctl.vehicle.tire.combined_forces`), and so are they. With fixed slips a
    full braking on mu 0.4 held the wheels at 4x the peak's slip and stopped in 1.29x the ideal
    distance (1.02x dry), with little side force to steer by.
    """
    s = -kappa
    start = mu * slip_start
    if s <= start:
        return 1.0
    return max(0.0, 1.0 - (s - start) / (mu * (slip_full - slip_start)))


@njit(cache=True)
def brake_torque_on_wheel(t_cmd: float, omega: float, hold_speed: float, t_drive: float) -> float:
    """Torque opposing wheel spin [N m]: ``t_cmd`` in full above ``hold_speed``; below it a
    regularised Coulomb friction (proportional to the spin: no sign chatter at rest), plus, as
    the wheel stops, the static friction that cancels the drive's torque ``t_drive`` (up to
    ``t_cmd`` in all).

    With ``s = omega / hold_speed`` in [-1, 1]: ``clip(t_cmd s + (1 - |s|) t_drive, +-t_cmd)``.
    The regularised friction alone is a damper at rest: a brake that outweighs the drive 3 to 1
    let the car creep on at 0.07 m/s, where this one holds it; its slope in ``omega`` is the same,
    so the 1 ms step stays stable. The road's reaction is left to the regularised part: cancelling
    it too holds the wheel rigidly and leaves the tyre's compliance undamped (the car rocked back
    at 0.1 m/s after a stop).
    """
    s = max(-1.0, min(1.0, omega / hold_speed))
    return max(-t_cmd, min(t_cmd, t_cmd * s + (1.0 - abs(s)) * t_drive))
