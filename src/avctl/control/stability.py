"""The side-slip criterion (eq. 13) and the steering bound it implies (eq. 14-15)."""

from __future__ import annotations

import math

BETA_FLOOR_DEG = 0.5
"""Eq. 13 falls to zero near 96 m/s; we keep at least this bound [deg]."""


def sideslip_bound_rad(vx_mps: float) -> float:
    """Eq. 13 with PAPER.md's correction: ``beta_max = 10 deg - 7 deg v^2 / (40 m/s)^2`` [rad]."""
    return math.radians(max(10.0 - 7.0 * vx_mps**2 / 40.0**2, BETA_FLOOR_DEG))


def steering_bound_rad(vx_mps: float, lf_m: float, lr_m: float) -> float:
    """Eq. 15: ``|delta_f| <= atan((l_f + l_r) tan(beta_max) / l_r)`` [rad].

    From the kinematic side slip at the CG, ``beta = atan(l_r tan(delta_f) / (l_f + l_r))``
    (eq. 14 with delta_r = 0; the paper's a is our l_r).
    """
    return math.atan((lf_m + lr_m) * math.tan(sideslip_bound_rad(vx_mps)) / lr_m)
