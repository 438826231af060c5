"""Magic Formula tyre (eq. 5) with combined slip by the normalised-slip method.

Pure slip: ``F = F_z D sin(C atan(B s - E (B s - atan(B s))))`` (eq. 5), ``s`` the longitudinal
slip ratio kappa or the slip angle alpha [rad]. Combined slip: both slips are normalised by their
peak slips, ``s_x = kappa / kappa_peak``, ``s_y = alpha / alpha_peak``, ``s = hypot(s_x, s_y)``; each
force is its pure-slip curve evaluated at the combined ``s`` and weighted by its share ``s_i / s``.
So the resultant stays within the friction ellipse, and either pure-slip curve is recovered exactly
when the other slip is zero.

Load and friction dependence (MF 5.2 style): the slip stiffnesses ``B C D F_z`` do not change with
road friction mu; the peak ``D`` scales with mu, so ``B`` is recomputed from stiffness and peak.
The lateral stiffness is degressive in load, ``K_y = p_Ky1 F_z0 sin(2 atan(F_z / (p_Ky2 F_z0)))``,
and the lateral peak falls with load, ``D_y = D_y0 (1 + p_Dy2 (F_z - F_z0) / F_z0)``.
"""

from __future__ import annotations

import math

from numba import njit


def peak_argument(c: float, e: float) -> float:
    """The ``x = B s`` at which eq. 5 peaks: ``C atan(x - E (x - atan x)) = pi / 2``.

    Only defined for ``C > 1``; for ``C <= 1`` the curve rises monotonically and we return a large
    argument (the curve is then treated as saturating far out).
    """
    if c <= 1.0:
        return 50.0
    target = math.tan(math.pi / (2.0 * c))

    def gap(x: float) -> float:  # increasing in x for E <= 1
        return x - e * (x - math.atan(x)) - target

    lo, hi = 1e-9, 1e6
    if gap(lo) > 0 or gap(hi) < 0:
        raise ValueError(f"the Magic Formula with C = {c}, E = {e} has no peak below x = {hi:g}")
    while hi - lo > 1e-13 * hi:  # bisection to a relative 1e-13 (no scipy at import)
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if gap(mid) > 0 else (mid, hi)
    return 0.5 * (lo + hi)


@njit(cache=True)
def magic_formula(x: float, c: float, e: float) -> float:
    """Normalised eq. 5, ``sin(C atan(x - E (x - atan x)))`` of the argument ``x = B s``."""
    return math.sin(c * math.atan(x - e * (x - math.atan(x))))


@njit(cache=True)
def lateral_stiffness(fz: float, k1_fz0: float, p_ky2: float, fz0: float) -> float:
    """Cornering stiffness of one tyre [N/rad] at vertical load ``fz`` [N] (MF 5.2 form)."""
    return k1_fz0 * math.sin(2.0 * math.atan(fz / (p_ky2 * fz0)))


@njit(cache=True)
def lateral_peak_and_shape(fz, mu, params):  # type: ignore[no-untyped-def]
    """The lateral curve's peak ``D_y`` (of the load, per unit of it) and its ``B_y`` [1/rad] at load
    ``fz`` [N] on a road of ``mu``: degressive stiffness, load-sensitive peak."""
    dfz = (fz - params.tire_nominal_load_n) / params.tire_nominal_load_n
    dy = mu * params.tire_lat_d * (1.0 + params.tire_lat_friction_load_sensitivity * dfz)
    dy = max(dy, 0.05 * mu)
    ky = lateral_stiffness(
        fz, params.tire_lat_k1_fz0, params.tire_lat_stiffness_load_curvature, params.tire_nominal_load_n
    )
    return dy, ky / (params.tire_lat_c * dy * fz)


@njit(cache=True)
def lateral_peak_slip_rad(fz, mu, params):  # type: ignore[no-untyped-def]
    """The slip angle at which the pure lateral force peaks [rad] (``B_y alpha`` at eq. 5's peak
    argument) at load ``fz`` [N] on a road of ``mu``: the stiffness does not change with mu and
    the peak does, so the peak slip is proportional to mu (0.19 rad dry, 0.076 at mu 0.4 for the
    paper's car's front tyres)."""
    return params.tire_lat_peak_x / lateral_peak_and_shape(fz, mu, params)[1]


@njit(cache=True)
def combined_forces(kappa, alpha, fz, mu, params):  # type: ignore[no-untyped-def]
    """Longitudinal and lateral force of one tyre [N] at slip ratio ``kappa`` and slip angle
    ``alpha`` [rad] (positive alpha gives a positive lateral force), load ``fz`` [N], road ``mu``.

    ``params`` is the plant's kernel parameter tuple (:func:`avctl.vehicle.dynamics.kernel_params`).
    """
    if fz <= 0.0:
        return 0.0, 0.0
    # Longitudinal: stiffness B C D F_z fixed at mu = 1; peak scales with mu.
    dx = mu * params.tire_long_d
    bx = params.tire_long_b * params.tire_long_d / dx
    dy, by = lateral_peak_and_shape(fz, mu, params)
    sx = kappa * bx / params.tire_long_peak_x
    sy = alpha * by / params.tire_lat_peak_x
    s = math.sqrt(sx * sx + sy * sy)
    if s < 1e-9:
        # Linear limit of eq. 5: F = B C D F_z s.
        return bx * params.tire_long_c * dx * fz * kappa, by * params.tire_lat_c * dy * fz * alpha
    fx_s = fz * dx * magic_formula(s * params.tire_long_peak_x, params.tire_long_c, params.tire_long_e)
    fy_s = fz * dy * magic_formula(s * params.tire_lat_peak_x, params.tire_lat_c, params.tire_lat_e)
    return fx_s * sx / s, fy_s * sy / s


def nominal_cornering_stiffness(p) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Per-tyre cornering stiffness (front, rear) [N/rad] at the static loads on a flat road.

    What a controller may know of the car from its tyre data sheet; ``p`` is a VehicleParams.
    """
    fz0, pky2 = p.tire_nominal_load_n, p.tire_lat_stiffness_load_curvature
    k1 = p.tire_lat_b * p.tire_lat_c * p.tire_lat_d * fz0 / math.sin(2.0 * math.atan(1.0 / pky2))
    fz_f, fz_r = p.static_axle_loads_n
    return float(lateral_stiffness(fz_f / 2, k1, pky2, fz0)), float(lateral_stiffness(fz_r / 2, k1, pky2, fz0))
