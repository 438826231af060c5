"""The side-slip criterion (eq. 13), the steering bound it implies (eq. 14-15) and where it applies;
and the throttle's cut while a driven axle slides (:class:`TractionCut`, ours).

Eq. 15 is a high-speed stability limit: it keeps the kinematic side slip below beta_max. The paper
applies it at every speed, where at 5 m/s it leaves the car a turning radius of about 9 m, and a
junction turn of 6 m cannot be taken at any speed. A side slip is a hazard only where the tyres can
be brought near their limit; at 5 m/s full lock turns the car at 2-3 m/s^2. So we apply eq. 15 only
above the speed at which the steering it allows would still give a harmless lateral acceleration
(``free_lateral_accel_mps2``): the bound is the larger of eq. 15's and the kinematic steering
``atan(L a_free / v^2)`` that turns the car at ``a_free``, capped by the car's geometric lock. At
the paper's speeds (14-20 m/s) that steering is below eq. 15's bound and nothing changes; below
about 7 m/s the car may use its full lock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from avctl.vehicle.dynamics import kernel_params
from avctl.vehicle.params import VehicleParams
from avctl.vehicle.plant import Measurement
from avctl.vehicle.tire import lateral_peak_slip_rad

BETA_FLOOR_DEG = 0.5
"""Eq. 13 falls to zero near 96 m/s; we keep at least this bound [deg]."""


def sideslip_bound_rad(vx_mps: float) -> float:
    """Eq. 13 with PAPER.md's correction: ``beta_max = 10 deg - 7 deg v^2 / (40 m/s)^2`` [rad]."""
    return math.radians(max(10.0 - 7.0 * vx_mps**2 / 40.0**2, BETA_FLOOR_DEG))


def sideslip_steering_bound_rad(vx_mps: float, lf_m: float, lr_m: float) -> float:
    """Eq. 15: ``|delta_f| <= atan((l_f + l_r) tan(beta_max) / l_r)`` [rad].

    From the kinematic side slip at the CG, ``beta = atan(l_r tan(delta_f) / (l_f + l_r))``
    (eq. 14 with delta_r = 0; the paper's a is our l_r).
    """
    return math.atan((lf_m + lr_m) * math.tan(sideslip_bound_rad(vx_mps)) / lr_m)


def steering_bound_rad(
    vx_mps: float,
    lf_m: float,
    lr_m: float,
    steer_max_rad: float,
    lock_rad: float,
    sideslip: bool = True,
    free_lateral_accel_mps2: float = 0.0,
) -> float:
    """The one steering bound every lateral law obeys [rad] (see the module doc).

    ``steer_max_rad`` is eq. 23's u_max (Table II), ``lock_rad`` the car's geometric limit. With
    ``sideslip`` the bound is ``min(u_max, eq. 15)``, raised at low speed to the steering that
    turns the car at ``free_lateral_accel_mps2`` (0: eq. 15 at every speed, the paper's rule), and
    never above the lock.
    """
    if not sideslip:
        return min(steer_max_rad, lock_rad)
    bound = min(steer_max_rad, sideslip_steering_bound_rad(max(vx_mps, 0.1), lf_m, lr_m))
    if free_lateral_accel_mps2 > 0.0:
        v2 = max(vx_mps, 0.1) ** 2
        bound = max(bound, math.atan((lf_m + lr_m) * free_lateral_accel_mps2 / v2))
    return min(bound, lock_rad)


@dataclass(frozen=True)
class SteeringLimits:
    """The one steering bound and rate limit every lateral law obeys, the MPC's own QP included."""

    lf_m: float
    lr_m: float
    steer_max_rad: float
    """Eq. 23's u_max [rad]."""
    lock_rad: float
    """The car's geometric limit [rad]."""
    sideslip: bool
    """Tighten by eq. 15."""
    free_lateral_accel_mps2: float
    """See :func:`steering_bound_rad`."""
    step_max_rad: float
    """The largest change per sample [rad]."""

    def bound(self, vx_mps: float) -> float:
        """Eq. 23's bound, tightened by eq. 15 where it applies, at speed ``vx_mps`` [rad]."""
        return steering_bound_rad(
            vx_mps, self.lf_m, self.lr_m, self.steer_max_rad, self.lock_rad, self.sideslip,
            self.free_lateral_accel_mps2,
        )  # fmt: skip

    def apply(self, raw_rad: float, prev_rad: float, bound_rad: float) -> float:
        """``raw_rad`` moved at most one step from ``prev_rad`` and clipped to the bound [rad]; a
        non-finite answer holds the last angle."""
        if not math.isfinite(raw_rad):
            return prev_rad
        step = min(max(raw_rad - prev_rad, -self.step_max_rad), self.step_max_rad)
        return min(max(prev_rad + step, -bound_rad), bound_rad)


def kinematic_sideslip_rad(delta_rad: float, lf_m: float, lr_m: float) -> float:
    """Eq. 14: the CG side slip of a car rolling without tyre slip, ``atan(l_r tan(delta) / L)`` [rad]."""
    return math.atan(lr_m * math.tan(delta_rad) / (lf_m + lr_m))


def understeer_gradient(mass_kg: float, lf_m: float, lr_m: float, cf_n_rad: float, cr_n_rad: float) -> float:
    """``K = m / L (l_r / C_f - l_f / C_r)`` with axle stiffnesses ``C = 2 c`` [rad / (m/s^2)].

    The steady-state steering for a curvature kappa at speed v is ``delta = L kappa + K v^2 kappa``
    (linear bicycle model, eq. 8, with the per-tyre ``cf, cr`` of the LPV model).
    """
    wheelbase = lf_m + lr_m
    return mass_kg / wheelbase * (lr_m / (2.0 * cf_n_rad) - lf_m / (2.0 * cr_n_rad))


TRACTION_CUT_MIN_SPEED_MPS = 3.0
"""Below this the traction cut never fires: the measured slip angles are then the kinematics' more
than the tyres' (a tight turn at walking pace)."""


@dataclass(frozen=True)
class TractionCut:
    """No throttle while a driven axle's tyres slide sideways (ours; ``pid.traction_cut``): the
    measured slip angle past the slip at which the nominal tyre's side force peaks on the road the
    estimate reads (:func:`~avctl.vehicle.tire.lateral_peak_slip_rad`, at the static loads). Past
    that peak a driven tyre has no side force to spare, and under drive it spins, which the
    normalised-slip combined force (:mod:`avctl.vehicle.tire`) charges to its side force first: on
    the lane change on mu 0.4, untold, the front tyres of a front-driven car, still driven at
    0.3 of their load, reached a slip angle of 0.17 rad for a peak at 0.076 and gave 0.2 of their
    load sideways. What a car's stability control does on understeer, minus the wheel brakes we do
    not command one by one. On a dry road the peak is at 0.19 rad, which the paper's runs never
    reach."""

    driven: tuple[bool, bool]
    """Whether the (front, rear) axle is driven."""
    peak_slip_dry_rad: tuple[float, float]
    """A (front, rear) tyre's peak slip on a road of mu 1 at its static load [rad]; on a road of
    mu it is mu times that (:func:`~avctl.vehicle.tire.lateral_peak_slip_rad`), so a step costs
    no call of the compiled tyre model."""

    @classmethod
    def of(cls, car: VehicleParams) -> TractionCut:
        share, kernel = car.drive_front_share, kernel_params(car)
        peaks = tuple(lateral_peak_slip_rad(0.5 * axle, 1.0, kernel) for axle in car.static_axle_loads_n)
        return cls((share > 0.0, share < 1.0), (peaks[0], peaks[1]))

    def sliding(self, m: Measurement, mu: float) -> bool:
        """A driven axle's measured slip angle is past its tyres' peak on a road of ``mu``."""
        if not m.vx_mps >= TRACTION_CUT_MIN_SPEED_MPS:  # NaN too
            return False
        slips = (m.alpha_front_rad, m.alpha_rear_rad)
        return any(
            driven and abs(alpha) > mu * peak
            for driven, alpha, peak in zip(self.driven, slips, self.peak_slip_dry_rad, strict=True)
        )
