"""Recursive least squares for the cornering stiffnesses (eq. 9-11), and the road's friction.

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
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.plant import Measurement
from avctl.vehicle.road_load import drag_n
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


@njit(cache=True)
def _curve_force(k, mu, alpha, spread, fz_left, fz_right, ux, params):  # type: ignore[no-untyped-def]
    """The nominal tyres' axle force [N] at ``k`` times their slips, the axle's mean ``alpha`` plus
    and minus the ``spread`` (left, right), on a road of ``mu`` with the longitudinal share ``ux``
    of it taken (the ellipse's ``mu_y``)."""
    mu_y = math.sqrt(max(mu * mu - ux * ux, 1e-4))
    left = combined_forces(0.0, k * (alpha + spread), fz_left, mu_y, params)[1]
    return left + combined_forces(0.0, k * (alpha - spread), fz_right, mu_y, params)[1]


@njit(cache=True)
def _curve_normal_equations(k, mu, samples, params):  # type: ignore[no-untyped-def]
    """Gauss-Newton's ``J^T W J`` (a11, a12, a22) and ``J^T W r`` (g1, g2), chi^2 and the number
    of samples at (k, mu); the Jacobian by forward differences (0.1 %). A sample of noise 0 is
    an empty slot."""
    a11 = a12 = a22 = g1 = g2 = chi2 = 0.0
    n = 0
    for i in range(samples.shape[1]):
        alpha, spread, force, fz_left, fz_right, ux, sigma = samples[:, i]
        if sigma <= 0.0:
            continue
        f = _curve_force(k, mu, alpha, spread, fz_left, fz_right, ux, params)
        dk = (_curve_force(k * 1.001, mu, alpha, spread, fz_left, fz_right, ux, params) - f) / (0.001 * k)
        dm = (_curve_force(k, mu * 1.001, alpha, spread, fz_left, fz_right, ux, params) - f) / (0.001 * mu)
        w = 1.0 / (sigma * sigma)
        r = force - f
        a11 += w * dk * dk
        a12 += w * dk * dm
        a22 += w * dm * dm
        g1 += w * dk * r
        g2 += w * dm * r
        chi2 += w * r * r
        n += 1
    return a11, a12, a22, g1, g2, chi2, n


@njit(cache=True)
def fit_slip_curve(samples, k0, mu0, mu_lo, mu_hi, params):  # type: ignore[no-untyped-def]
    """Weighted least squares of an axle's samples (columns of its mean slip and the half
    difference of its wheels' [rad], its force [N], the two wheel loads [N], the longitudinal
    share of mu and the noise [N]; see :class:`SlipCurve`) on the nominal tyre with
    its slip scaled by ``k`` and the road's ``mu``. A softer tyre scales the whole curve and a
    slippery road bends it earlier, so the two are told apart by the curve's shape. Gauss-Newton
    from (k0, mu0), k in [0.5, 1.5], mu in [mu_lo, mu_hi]. Returns (k, mu, standard deviation of
    mu, chi^2, samples): the Gauss-Newton covariance, scaled up by the reduced chi^2 where the
    residuals exceed the noise (the model's own error)."""
    k, mu = k0, mu0
    for _ in range(6):
        a11, a12, a22, g1, g2, _chi2, _n = _curve_normal_equations(k, mu, samples, params)
        det = a11 * a22 - a12 * a12
        if not det > 1e-12 * a11 * a22:
            return k, mu, math.inf, 0.0, 0
        step_k = (a22 * g1 - a12 * g2) / det
        step_mu = (a11 * g2 - a12 * g1) / det
        k = min(max(k + min(max(step_k, -0.2), 0.2), 0.5), 1.5)
        mu = min(max(mu + min(max(step_mu, -0.2), 0.2), mu_lo), mu_hi)
        if abs(step_k) < 1e-4 and abs(step_mu) < 1e-4:
            break
    a11, a12, a22, _g1, _g2, chi2, n = _curve_normal_equations(k, mu, samples, params)
    det = a11 * a22 - a12 * a12
    if not det > 1e-12 * a11 * a22 or n < 3:
        return k, mu, math.inf, chi2, n
    return k, mu, math.sqrt(a11 / det * max(chi2 / (n - 2), 1.0)), chi2, n


@njit(cache=True)
def curve_evidence_below(samples, k0, mu_test, chi2_best, n, params):  # type: ignore[no-untyped-def]
    """How much worse the samples fit a road of ``mu_test`` than the best fit (its ``chi2_best``
    over ``n`` samples, the stiffness scale ``k0``; :func:`fit_slip_curve`): the rise of chi^2
    with the stiffness scale fitted again at ``mu_test`` (Gauss-Newton on ``k`` alone), over the
    best fit's reduced chi^2 where that exceeds 1. A likelihood ratio,
    which holds where the fit's covariance does not: near the linear range a low mu and a
    stiffer tyre explain noisy samples almost alike, and the covariance calls the low mu sure."""
    k = k0
    for _ in range(6):
        a11, _a12, _a22, g1, _g2, _chi2, _n = _curve_normal_equations(k, mu_test, samples, params)
        if not a11 > 0.0:
            return 0.0
        step = g1 / a11
        k = min(max(k + min(max(step, -0.2), 0.2), 0.5), 1.5)
        if abs(step) < 1e-4:
            break
    chi2_test = _curve_normal_equations(k, mu_test, samples, params)[5]
    if n < 3:
        return 0.0
    return (chi2_test - chi2_best) / max(chi2_best / (n - 2), 1.0)


MIN_CURVE_SPEED_MPS = 3.0
"""Below this the slip curve takes no samples: the slips are the kinematics' more than the tyres'."""


class SlipCurve:
    """An axle's force-slip samples of the last ``size`` steps (``FrictionSettings.observation =
    "curve"``), the stiffness scale of its last accepted fit and the mu of its last fit (the next
    fit starts there)."""

    def __init__(self, size: int) -> None:
        self.samples = np.zeros((7, size))  # alpha, spread, F, F_z left, F_z right, u_x, noise (0: none)
        self.head = 0
        self.k = 1.0
        self.mu = 1.0

    def reset(self) -> None:
        self.samples[:] = 0.0
        self.head = 0
        self.k = 1.0
        self.mu = 1.0

    def add(self, *sample: float) -> None:
        """This step's sample, or ``add()`` for a step without one."""
        self.samples[:, self.head] = sample if sample else 0.0
        self.head = (self.head + 1) % self.samples.shape[1]


MASS_ACCEL_MIN_MPS2 = 0.4
"""The mass learns only while the car speeds up at least this hard [m/s^2]: there ``m a_x`` is most of
the drive, and the unknown wind and grade are a small share of it."""
MASS_LATERAL_MAX_MPS2 = 1.0
"""... and turns less than this [m/s^2] (the steering's drag on the front tyres is left out)."""
MASS_PRIOR_SAMPLES = 5.0
"""The declared mass counts as this many samples at 1 m/s^2 (half a second of a firm start)."""
MASS_FORGETTING = 0.998
"""Per sample: the mass remembers about 500 samples (50 s of speeding up)."""
MASS_RANGE = (0.7, 1.6)
"""The estimate's bounds, as multiples of the declared mass."""


class MassEstimate:
    """The car's mass from its drive (ours): speeding up on a straight, the motor's force at the
    driven wheels ``F = i T_m / r_w`` (the measured torque) less the declared car's drag and the
    wheels' spin-up ``4 I_w a_x / r_w^2`` is ``m (a_x + c_rr g)``; least squares with forgetting,
    starting from the declared mass. The friction estimate needs it: it divides the tyres' forces
    by the loads, and a car 30 % heavier than declared, loaded as declared, reads a road 30 %
    grippier than it is. The wind and the grade it does not know bias it by their share of the
    drive (measured: +0.5 % on the dry general run, +2 % in the lane change's wind)."""

    def __init__(self, car: VehicleParams) -> None:
        self.car = car
        self.kernel = kernel_params(car)
        self.wheels_equivalent_mass_kg = 4.0 * car.wheel_inertia_kgm2 / car.wheel_radius_m**2
        """The four wheels' spin inertia as a mass [kg] (``4 I_w / r_w^2``): the drive speeds them up
        too (2 % of the paper's car, which the estimate read as mass before it took this out)."""
        self.reset()

    def reset(self) -> None:
        self._s_phi2 = MASS_PRIOR_SAMPLES
        self._s_zphi = MASS_PRIOR_SAMPLES * self.car.mass_kg
        self.mass_kg = self.car.mass_kg

    def update(self, m: Measurement) -> float:
        """One step; the estimate [kg]."""
        car = self.car
        drive = car.gear_ratio * m.motor_torque_nm / car.wheel_radius_m
        speeding_up = drive > 0.0 and m.ax_mps2 >= MASS_ACCEL_MIN_MPS2 and abs(m.ay_mps2) <= MASS_LATERAL_MAX_MPS2
        if not (speeding_up and m.vx_mps >= MIN_CURVE_SPEED_MPS):  # NaNs fail the comparisons
            return self.mass_kg
        phi = m.ax_mps2 + car.rolling_resistance_coefficient * GRAVITY_MPS2
        z = drive - drag_n(m.vx_mps, self.kernel) - self.wheels_equivalent_mass_kg * m.ax_mps2
        self._s_phi2 = MASS_FORGETTING * self._s_phi2 + phi * phi
        self._s_zphi = MASS_FORGETTING * self._s_zphi + z * phi
        lo, hi = MASS_RANGE
        self.mass_kg = min(max(self._s_zphi / self._s_phi2, lo * car.mass_kg), hi * car.mass_kg)
        return self.mass_kg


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
    longitudinal transfer, and the lateral transfer by the roll-stiffness share, all of the mass the
    car's drive shows (:class:`MassEstimate`). Near the limit it
    is exactly as good as the tyre model: it needs the tyres to slide a little to see the limit, so
    the first bend on a slippery road is taken at the assumed friction.

    That is the ``"point"`` observation, one sample at a time. The ``"curve"`` one
    (``FrictionSettings.observation``) fits each axle's last few seconds of samples for both the
    stiffness scale and mu (:func:`fit_slip_curve`, :class:`SlipCurve`), so that a bend well
    inside the grip tells a slippery road (a curve that bends early) from a softer tyre (a curve
    scaled); it trusts the data sheet's curve shape and the car's mass a little further from the
    limit, and says so where it misreads (``docs/controllers.md``).
    """

    def __init__(
        self,
        assumed_mu: float,
        car: VehicleParams,
        settings: FrictionSettings | None = None,
        memory_s: float = 0.0,
        curve_steps: int = 0,
        sensor_noise: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        """``memory_s``: :attr:`FrictionSettings.planning_memory_s` (0: none);
        ``curve_steps``: the steps of the slip-curve window (0: each sample on its own, the
        ``"point"`` observation); ``sensor_noise``: the force [N] and slip [rad] sensors' noise
        (standard deviations), which the curve's fit weighs its evidence by."""
        self.settings = settings or FrictionSettings()
        self.assumed = assumed_mu
        self.memory_s = memory_s
        self.curves = (SlipCurve(curve_steps), SlipCurve(curve_steps)) if curve_steps > 0 else None
        self.sensor_noise = sensor_noise
        self.kernel = kernel_params(car)
        self.nominal_stiffness = nominal_cornering_stiffness(car)
        self.car = car
        self.mass = MassEstimate(car) if self.settings.estimate_mass else None
        self.reset()

    def reset(self) -> None:
        if self.mass is not None:
            self.mass.reset()
        self.mu = self.assumed
        self.lowest = self.assumed
        """The lowest estimate, returning to the assumed mu in ``memory_s`` (with a memory)."""
        self.observations = 0
        for curve in self.curves or ():
            curve.reset()

    @property
    def mu_for_planning(self) -> float:
        """The friction to plan with: the estimate (or with a memory, its remembered low) once
        clearly below the assumed mu, else that."""
        mu = min(self.mu, self.lowest) if self.memory_s > 0 else self.mu
        return mu if mu < (1.0 - self.settings.plan_margin) * self.assumed else self.assumed

    def wheel_loads(self, ax_mps2: float, ay_mps2: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(left, right) loads of the front and rear axle [N] (quasi-static transfer), of the
        estimated mass (:class:`MassEstimate`) or the declared one."""
        car = self.car
        mass = self.mass_kg
        front, rear = (w * mass / car.mass_kg for w in car.static_axle_loads_n)
        shift = mass * car.cg_height_m / car.wheelbase_m * ax_mps2
        front, rear = front - shift, rear + shift
        roll = mass * ay_mps2 * car.cg_height_m
        d_front = roll * car.roll_stiffness_front_share / car.track_front_m
        d_rear = roll * (1.0 - car.roll_stiffness_front_share) / car.track_rear_m
        # A left turn (a_y > 0) loads the right wheels.
        return (0.5 * front - d_front, 0.5 * front + d_front), (0.5 * rear - d_rear, 0.5 * rear + d_rear)

    @property
    def mass_kg(self) -> float:
        """The car's mass the loads are of [kg]: estimated, or the declared one."""
        return self.car.mass_kg if self.mass is None else self.mass.mass_kg

    def longitudinal_forces(self, ax_mps2: float) -> tuple[float, float]:
        """Front and rear axle longitudinal forces [N]: ``m a_x`` on the driven axles when
        accelerating, split as the brakes split it when slowing (drag and rolling resistance are
        left out: a few hundred newtons that only make the estimate a little conservative)."""
        car = self.car
        total = self.mass_kg * ax_mps2
        if total >= 0:
            front = car.drive_front_share
        else:
            front = car.brake_front_share
        return total * front, total * (1.0 - front)

    def update(self, m: Measurement, stiffness_n_rad: tuple[float, float], dt_s: float) -> float:
        """One step with a measurement and the RLS's per-tyre stiffnesses (c_f, c_r)."""
        s = self.settings
        if not s.enabled:
            return self.mu
        if self.mass is not None:
            self.mass.update(m)
        seen = False
        floor = s.mu_min
        ax, ay = m.ax_mps2, m.ay_mps2
        usable = math.isfinite(ax) and math.isfinite(ay) and abs(ax) < s.longitudinal_accel_max_mps2
        axles = (
            (m.fy_front_n, m.fy_rear_n),
            (m.alpha_front_rad, m.alpha_rear_rad),
            stiffness_n_rad,
            self.nominal_stiffness,
            self.wheel_loads(ax, ay) if usable else ((0.0, 0.0), (0.0, 0.0)),
            self.longitudinal_forces(ax) if usable else (0.0, 0.0),
            self.curves or (None, None),
            self.slip_spreads(m) if self.curves and usable else (math.nan, math.nan),
        )
        for f, a, c, c_nominal, (fz_l, fz_r), fx, curve, spread in zip(*axles, strict=True):
            if not (usable and math.isfinite(f) and math.isfinite(a)) or min(fz_l, fz_r) <= 0:
                if curve is not None:
                    curve.add()
                continue
            fz = fz_l + fz_r
            ux = min(abs(fx) / fz, 0.99 * self.assumed)  # the longitudinal share of mu
            # The curve where it is sure; at the limit, where it may not be (sliding tyres, a
            # window too short to fit), the sample on its own as ever.
            mu_obs = -1.0 if curve is None else self._curve_observation(curve, f, a, spread, fz_l, fz_r, ux, c_nominal)
            if mu_obs < 0.0 and abs(a) >= s.slip_min_rad:
                mu_obs = self._point_observation(f, abs(a) * c / c_nominal, fz_l, fz_r, ux)
            elif mu_obs < 0.0:
                continue
            if abs(a) >= s.slip_min_rad:
                floor = max(floor, math.hypot(f, fx) / fz)
            if mu_obs < 0.0:
                continue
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

    def _point_observation(self, force: float, a_eq: float, fz_l: float, fz_r: float, ux: float) -> float:
        """The road's mu from one sample at the nominal tyre's slip ``a_eq`` that gives the RLS's
        linear force, or -1 in the linear range."""
        mu_y_hi = math.sqrt(self.assumed**2 - ux**2)  # lateral peak on the assumed road
        mu_y = axle_friction_observation(force, a_eq, fz_l, fz_r, mu_y_hi, self.settings.sensitivity_min, self.kernel)
        return -1.0 if mu_y < 0.0 else math.hypot(mu_y, ux)

    def slip_spreads(self, m: Measurement) -> tuple[float, float]:
        """Half the difference of the left and the right wheel's slip angle on each axle [rad], from
        the measured motion as the plant's kinematics give it: in a tight turn the inner wheel's
        slip is well below the outer one's (at 5.6 m/s on a 10 m radius: 0 and 0.04 rad about a
        mean of 0.02), and the two on a curved force law sum to less than twice the mean's force.
        NaN (no sample) below :data:`MIN_CURVE_SPEED_MPS` or without the motion."""
        car, vx, vy, r = self.car, m.vx_mps, m.vy_mps, m.r_rad_s
        if not (math.isfinite(vy) and math.isfinite(r) and math.isfinite(m.delta_rad)) or not vx >= MIN_CURVE_SPEED_MPS:
            return math.nan, math.nan
        out = []
        for x_w, half_track, delta in (
            (car.cg_to_front_axle_m, 0.5 * car.track_front_m, m.delta_rad),
            (-car.cg_to_rear_axle_m, 0.5 * car.track_rear_m, 0.0),
        ):
            slips = []
            for y_w in (half_track, -half_track):
                vxw, vyw = vx - r * y_w, vy + r * x_w
                cd, sd = math.cos(delta), math.sin(delta)
                slips.append(-math.atan((-vxw * sd + vyw * cd) / (vxw * cd + vyw * sd)))
            out.append(0.5 * (slips[0] - slips[1]))
        return out[0], out[1]

    def _curve_observation(
        self,
        curve: SlipCurve,
        force: float,
        alpha: float,
        spread: float,
        fz_l: float,
        fz_r: float,
        ux: float,
        c_nominal: float,
    ) -> float:
        """Adds the sample to the axle's window; the window's fitted mu while this sample's tyre
        works (``slip_min_rad``) and the fit is sure of it (``curve_sd_max``, ``curve_z_min``; below
        the planning threshold, also ``curve_evidence_min``), else -1."""
        s = self.settings
        if not math.isfinite(spread) or abs(alpha) < s.curve_slip_min_rad or ux > s.curve_longitudinal_share_max:
            curve.add()
            return -1.0
        force_noise, slip_noise = self.sensor_noise
        noise = math.sqrt(s.curve_model_error_n**2 + force_noise**2 + (2.0 * c_nominal * slip_noise) ** 2)
        curve.add(alpha, spread, force, fz_l, fz_r, ux, noise)
        if abs(alpha) < s.slip_min_rad:
            return -1.0
        k, mu, sd, chi2, n = fit_slip_curve(curve.samples, curve.k, curve.mu, s.mu_min, self.assumed, self.kernel)
        curve.mu = mu  # the next fit starts here: a window one sample on barely moves it
        # Sure of the value, or at least that the road is well below the assumed one; and a road
        # slipperier than planning takes notice of must be clearly so: a road at that threshold
        # must fit clearly worse (the covariance alone is fooled by noise).
        if not (sd <= s.curve_sd_max or self.assumed - mu >= s.curve_z_min * sd):
            return -1.0
        threshold = (1.0 - s.plan_margin) * self.assumed
        if (
            mu < threshold
            and curve_evidence_below(curve.samples, k, threshold, chi2, n, self.kernel) < s.curve_evidence_min
        ):
            return -1.0
        curve.k = k
        return mu
