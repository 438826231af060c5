"""The road load of eq. 1: aerodynamic drag and rolling resistance, the one formula of each that
the plant, the CommonRoad adapter, the PID's feed-forward and its tuning model all use."""

from __future__ import annotations

import math

from numba import njit

RR_SMOOTH_SPEED_MPS = 0.05
"""Rolling resistance is scaled by tanh(v / this) so it vanishes at rest [m/s]."""


@njit(cache=True)
def drag_n(v_air, params):  # type: ignore[no-untyped-def]
    """Drag [N] at air speed ``v_air`` along the car [m/s], signed with it: rho c_d A v |v| / 2."""
    return 0.5 * params.air_density_kgm3 * params.drag_coefficient * params.frontal_area_m2 * v_air * abs(v_air)


@njit(cache=True)
def rolling_resistance_n(v, normal_load_n, params):  # type: ignore[no-untyped-def]
    """Rolling resistance [N] at speed ``v`` [m/s] on the tyres' total ``normal_load_n`` [N]:
    f_r N, faded out at rest (``RR_SMOOTH_SPEED_MPS``)."""
    return params.rolling_resistance * normal_load_n * math.tanh(v / RR_SMOOTH_SPEED_MPS)
