"""Aerodynamic forces: drag with the relative wind (eq. 1) and a crosswind side force and yaw moment.

Wind convention: ``wind_x, wind_y`` are the air's own velocity in the ground frame [m/s]. The
scenarios describe wind by a speed and the direction it comes *from*, measured counter-clockwise
from the ground X axis: 0 deg is a headwind for a car heading along +X (eq. 1's ``v + v_w``),
90 deg blows from the +Y side toward -Y.
"""

from __future__ import annotations

import math

from numba import njit

from avctl.vehicle.road_load import drag_n


def wind_velocity(speed_mps: float, from_direction_rad: float) -> tuple[float, float]:
    """The air's ground-frame velocity [m/s] for a wind of ``speed_mps`` coming from a direction."""
    return -speed_mps * math.cos(from_direction_rad), -speed_mps * math.sin(from_direction_rad)


@njit(cache=True)
def aero_forces(vx, vy, psi, wind_x, wind_y, params):  # type: ignore[no-untyped-def]
    """Body-frame aerodynamic force (F_x, F_y) [N] and yaw moment M_z [N m] about the CG.

    The relative air speed is the car's velocity minus the air's, in body axes; drag acts on its
    longitudinal part (eq. 1), the side force on its lateral part, at the centre of pressure.
    """
    c, s = math.cos(psi), math.sin(psi)
    u_rel = vx - (wind_x * c + wind_y * s)
    v_rel = vy - (-wind_x * s + wind_y * c)
    fx = -drag_n(u_rel, params)
    fy = -0.5 * params.air_density_kgm3 * params.side_force_coefficient * params.side_area_m2 * v_rel * abs(v_rel)
    return fx, fy, params.center_of_pressure_ahead_of_cg_m * fy
