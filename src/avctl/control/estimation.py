"""Recursive least squares for the cornering stiffnesses (eq. 9-11).

One scalar RLS per axle on ``|F_y| / 2 = c |alpha|`` (eq. 9 per tyre; the axle force is split over
its two tyres, the convention of the LPV model). Because the two axles' regressors are decoupled
(eq. 11's phi is diagonal), two scalar filters are exactly eq. 10-11's 2-parameter RLS.

Safeguards beyond the paper: a dead zone at small ``|alpha|`` (no information there, and noise
would drag the estimate), an upper slip limit (beyond it the tyre is saturated and the secant is
not a cornering stiffness), a cap on the covariance (no wind-up during long straight stretches),
and bounds on the estimate.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from avctl.settings.control import FrictionSettings, RLSSettings
from avctl.vehicle.dynamics import kernel_params
from avctl.vehicle.params import VehicleParams
from avctl.vehicle.plant import Measurement
from avctl.vehicle.tire import combined_forces, nominal_cornering_stiffness


class StiffnessRLS:
    """Per-tyre front and rear cornering stiffness estimates [N/rad]."""

    def __init__(self, cf0: float, cr0: float, settings: RLSSettings | None = None) -> None:
        self.settings = settings or RLSSettings()
        self._initial = np.array([cf0, cr0]) * self.settings.initial_scale
        self.reset()

    def reset(self) -> None:
        s = self.settings
        self.theta = np.clip(self._initial.copy(), s.stiffness_min_n_rad, s.stiffness_max_n_rad)
        self.p = np.full(2, s.initial_covariance)
        self.updates = np.zeros(2, dtype=int)

    @property
    def cf(self) -> float:
        return float(self.theta[0])

    @property
    def cr(self) -> float:
        return float(self.theta[1])

    def update(
        self,
        fy_front_axle_n: float,
        fy_rear_axle_n: float,
        alpha_front_rad: float,
        alpha_rear_rad: float,
        grip_n: tuple[float, float] = (math.inf, math.inf),
    ) -> tuple[float, float]:
        """One RLS step per axle (eq. 10); returns the (c_f, c_r) estimates. ``grip_n``: each axle's
        ``mu F_z`` [N] (see ``grip_share_max``)."""
        s = self.settings
        if not s.enabled:
            return self.cf, self.cr
        lam = s.forgetting_factor
        for i, (force, alpha) in enumerate(((fy_front_axle_n, alpha_front_rad), (fy_rear_axle_n, alpha_rear_rad))):
            z, phi = abs(float(force)) / 2.0, abs(float(alpha))  # per tyre; Python floats (a step's cost)
            if not (math.isfinite(z) and math.isfinite(phi)) or not s.slip_dead_zone_rad <= phi <= s.slip_max_rad:
                continue
            if 2.0 * z > s.grip_share_max * grip_n[i]:
                continue
            p, theta = float(self.p[i]), float(self.theta[i])
            k = p * phi / (lam + phi * p * phi)
            theta += k * (z - phi * theta)
            self.p[i] = min((p - k * phi * p) / lam, s.initial_covariance)
            self.theta[i] = min(max(theta, s.stiffness_min_n_rad), s.stiffness_max_n_rad)
            self.updates[i] += 1
        return self.cf, self.cr


@njit(cache=True)
def axle_lateral_force(alpha, fz_left, fz_right, mu, params):  # type: ignore[no-untyped-def]
    """Lateral force of an axle's two tyres [N] at slip angle ``alpha`` (pure lateral slip)."""
    return combined_forces(0.0, alpha, fz_left, mu, params)[1] + combined_forces(0.0, alpha, fz_right, mu, params)[1]


@njit(cache=True)
def mu_explaining(force, alpha, fz_left, fz_right, mu_hi, params):  # type: ignore[no-untyped-def]
    """The mu in [0.02, mu_hi] at which the tyre model gives ``|force|`` at ``|alpha|`` (bisection;
    the force grows with mu at a fixed slip); ``mu_hi`` when even that gives no more."""
    f, a = abs(force), abs(alpha)
    if axle_lateral_force(a, fz_left, fz_right, mu_hi, params) <= f:
        return mu_hi
    lo, hi = 0.02, mu_hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if axle_lateral_force(a, fz_left, fz_right, mid, params) < f:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True)
def axle_friction_observation(force, alpha, fz_left, fz_right, mu_hi, sensitivity_min, params):  # type: ignore[no-untyped-def]
    """The lateral mu that explains an axle's ``force`` at the nominal tyre's slip ``alpha``
    (:func:`mu_explaining`), or -1 where the force says too little of the peak: where 30 % less
    friction would lower it by less than ``sensitivity_min`` of itself (the linear range). One
    compiled call per axle: each call from Python costs more than the tyre model it runs."""
    full = axle_lateral_force(alpha, fz_left, fz_right, mu_hi, params)
    less = axle_lateral_force(alpha, fz_left, fz_right, 0.7 * mu_hi, params)
    if full - less < sensitivity_min * full:
        return -1.0
    return mu_explaining(force, alpha, fz_left, fz_right, mu_hi, params)


class FrictionEstimator:
    """The road's mu from the axle forces and slips the RLS sees (ours).

    The controller's tyre model is the nominal car's (its data sheet: the Magic Formula with its
    load dependence, :mod:`avctl.vehicle.tire`), with each axle's slip scaled by the RLS's
    stiffness over the nominal one, so that a stiffer or softer tyre is not read as a different
    road. Where that model's force at the measured slip depends on mu (past the linear range), the
    mu that explains the measured force is an observation; the estimate moves toward it, never
    stays below what the road has already delivered, and drifts back to the assumed mu without
    evidence. Traction and braking take their share of the grip: each axle's longitudinal force
    (``m a_x`` on the driven axle, or split as the brakes split it) leaves the lateral tyre the
    friction ellipse's ``mu_y = sqrt(mu^2 - (F_x / F_z)^2)``, so the lateral observation is of
    ``mu_y`` and the road's mu is ``sqrt(mu_y^2 + (F_x / F_z)^2)``. Loads: static, with the
    longitudinal transfer, and the lateral transfer by the roll-stiffness share. Near the limit it
    is exactly as good as the tyre model: it needs the tyres to slide a little to see the limit, so
    the first bend on a slippery road is taken at the assumed friction.
    """

    def __init__(
        self, assumed_mu: float, car: VehicleParams, settings: FrictionSettings | None = None, memory_s: float = 0.0
    ) -> None:
        """``memory_s``: :attr:`FrictionSettings.planning_memory_s` resolved (0: none)."""
        self.settings = settings or FrictionSettings()
        self.assumed = assumed_mu
        self.memory_s = memory_s
        self.kernel = kernel_params(car)
        self.nominal_stiffness = nominal_cornering_stiffness(car)
        self.car = car
        self.reset()

    def reset(self) -> None:
        self.mu = self.assumed
        self.lowest = self.assumed
        """The lowest estimate, returning to the assumed mu in ``memory_s`` (with a memory)."""
        self.observations = 0

    @property
    def mu_for_planning(self) -> float:
        """The friction to plan with: the estimate (or with a memory, its remembered low) once
        clearly below the assumed mu, else that."""
        mu = min(self.mu, self.lowest) if self.memory_s > 0 else self.mu
        return mu if mu < (1.0 - self.settings.plan_margin) * self.assumed else self.assumed

    def wheel_loads(self, ax_mps2: float, ay_mps2: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(left, right) loads of the front and rear axle [N] (quasi-static transfer)."""
        car = self.car
        front, rear = car.static_axle_loads_n
        shift = car.mass_kg * car.cg_height_m / car.wheelbase_m * ax_mps2
        front, rear = front - shift, rear + shift
        roll = car.mass_kg * ay_mps2 * car.cg_height_m
        d_front = roll * car.roll_stiffness_front_share / car.track_front_m
        d_rear = roll * (1.0 - car.roll_stiffness_front_share) / car.track_rear_m
        # A left turn (a_y > 0) loads the right wheels.
        return (0.5 * front - d_front, 0.5 * front + d_front), (0.5 * rear - d_rear, 0.5 * rear + d_rear)

    def longitudinal_forces(self, ax_mps2: float) -> tuple[float, float]:
        """Front and rear axle longitudinal forces [N]: ``m a_x`` on the driven axles when
        accelerating, split as the brakes split it when slowing (drag and rolling resistance are
        left out: a few hundred newtons that only make the estimate a little conservative)."""
        car = self.car
        total = car.mass_kg * ax_mps2
        if total >= 0:
            front = {"front": 1.0, "rear": 0.0, "all": 0.5}[car.driven_axle]
        else:
            front = car.brake_front_share
        return total * front, total * (1.0 - front)

    def update(self, m: Measurement, stiffness_n_rad: tuple[float, float], dt_s: float) -> float:
        """One step with a measurement and the RLS's per-tyre stiffnesses (c_f, c_r)."""
        s = self.settings
        if not s.enabled:
            return self.mu
        seen = False
        floor = s.mu_min
        ax, ay = m.ax_mps2, m.ay_mps2
        if math.isfinite(ax) and math.isfinite(ay) and abs(ax) < s.longitudinal_accel_max_mps2:
            axles = (
                (m.fy_front_n, m.fy_rear_n),
                (m.alpha_front_rad, m.alpha_rear_rad),
                stiffness_n_rad,
                self.nominal_stiffness,
                self.wheel_loads(ax, ay),
            )
            for f, a, c, c_nominal, (fz_l, fz_r), fx in zip(*axles, self.longitudinal_forces(ax), strict=True):
                if not (math.isfinite(f) and math.isfinite(a)) or min(fz_l, fz_r) <= 0 or abs(a) < s.slip_min_rad:
                    continue
                fz = fz_l + fz_r
                ux = min(abs(fx) / fz, 0.99 * self.assumed)  # the longitudinal share of mu
                floor = max(floor, math.hypot(f, fx) / fz)
                mu_y_hi = math.sqrt(self.assumed**2 - ux**2)  # lateral peak on the assumed road
                a_eq = abs(a) * c / c_nominal  # the nominal tyre's slip that gives the same linear force
                mu_y = axle_friction_observation(f, a_eq, fz_l, fz_r, mu_y_hi, s.sensitivity_min, self.kernel)
                if mu_y < 0.0:
                    continue
                mu_obs = math.hypot(mu_y, ux)
                self.mu += s.gain * (mu_obs - self.mu)
                self.observations += 1
                seen = True
        if not seen:
            self.mu += (self.assumed - self.mu) * min(dt_s / s.recovery_time_s, 1.0)
        self.mu = min(max(self.mu, floor), self.assumed)
        if self.memory_s > 0:
            self.lowest += (self.assumed - self.lowest) * min(dt_s / self.memory_s, 1.0)
            self.lowest = min(self.lowest, self.mu)
        return self.mu
