"""The PID tuning objective: speed-tracking MSE on the nonlinear longitudinal model (eq. 1-6).

The tuning model is the paper's, not the plant: one body, eq. 1 (drag with the wind along the
heading, rolling resistance, grade), the motor map and single gear (eq. 2-3), rigid wheels with
their inertia and damping (eq. 4 under its "negligible slip" assumption), traction and braking
capped by the Magic Formula's peak ``mu D F_z`` (eq. 5), the brakes of eq. 6 (through the plant's
per-MPa wheel torques), and the same pedal lags as the plant. The controller under test is the very
:func:`~avctl.control.pid.pid_update` the closed loop runs. The whole swarm is simulated in one
compiled call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from avctl.config import check_positive
from avctl.control.pid import PID_STATE_SIZE, PIDSettings, pedal_split, pid_update
from avctl.control.speed_planner import SpeedPlanner
from avctl.road.scenario import Scenario
from avctl.tuning.pso import PSOResult, PSOSettings, minimize
from avctl.vehicle.dynamics import RR_SMOOTH_SPEED_MPS, KernelParams, kernel_params
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.powertrain import motor_torque_limit


@dataclass(frozen=True)
class TuningSettings:
    """What `avctl tune-pid` searches and how."""

    optimizer: str = "improved-pso"
    """``improved-pso`` (eq. 17-19) or ``pso`` (constant coefficients)."""
    kp_bounds: tuple[float, float] = (0.25, 6.0)
    """Search range of Kp. [code]."""
    ki_bounds: tuple[float, float] = (0.001, 0.08)
    """Search range of Ki. [code]."""
    kd_bounds: tuple[float, float] = (0.1, 2.5)
    """Search range of Kd. [code]."""
    step_s: float = 0.01
    """Integration step of the longitudinal model [s]."""
    pso: PSOSettings = field(default_factory=PSOSettings)

    def __post_init__(self) -> None:
        if self.optimizer not in ("improved-pso", "pso"):
            raise ValueError(f"optimizer must be 'improved-pso' or 'pso', got {self.optimizer!r}")
        check_positive(self, "step_s")
        for name in ("kp_bounds", "ki_bounds", "kd_bounds"):
            lo, hi = getattr(self, name)
            if not 0 <= lo < hi:
                raise ValueError(f"{name} must be [low, high] with 0 <= low < high, got {[lo, hi]}")

    @property
    def bounds(self) -> np.ndarray:
        return np.array([self.kp_bounds, self.ki_bounds, self.kd_bounds])


@dataclass(frozen=True)
class SpeedProfile:
    """A scenario's speed task at the controller's sample instants."""

    t: np.ndarray
    v_ref: np.ndarray
    """Planned reference speed [m/s]."""
    a_ref: np.ndarray
    """Its time derivative [m/s^2] (for the optional feed-forward)."""
    headwind: np.ndarray
    """Wind component against the direction of travel [m/s] (eq. 1's v_w)."""
    grade: np.ndarray
    """Road grade [rad]."""
    mu: np.ndarray
    v0: float


def speed_profile(scenario: Scenario, planner: SpeedPlanner, ts: float, mu: float = 1.0) -> SpeedProfile:
    """Sample the scenario's planned speed, wind and road along the reference's own progress, on a
    road of friction ``mu`` (the one the controller assumes).

    The car is assumed to be where the reference speed would have taken it (s from integrating
    v_ref); the wind's component along the path heading there is eq. 1's v_w.
    """
    t = np.arange(0.0, scenario.duration_s + 1e-9, ts)
    v_ref = np.empty_like(t)
    headwind = np.empty_like(t)
    grade = np.empty_like(t)
    s = 0.0
    for k, tk in enumerate(t):
        v_ref[k] = planner.speed(tk, s)
        h = float(scenario.path.heading_at(s))
        wx, wy = scenario.wind.velocity(tk)
        headwind[k] = -(wx * math.cos(h) + wy * math.sin(h))
        grade[k] = float(scenario.grade_rad(s))
        s += v_ref[k] * ts
    a_ref = np.gradient(v_ref, ts) if t.size > 1 else np.zeros_like(t)
    return SpeedProfile(t, v_ref, a_ref, headwind, grade, np.full_like(t, mu), scenario.v0)


@njit(cache=True)
def _longitudinal_rate(v, thr, brk, headwind, grade, mu, kp):  # type: ignore[no-untyped-def]
    """dv/dt [m/s^2] of the tuning model at speed ``v`` with actuator states ``thr``, ``brk``."""
    g = GRAVITY_MPS2
    r = kp.wheel_radius
    omega_w = v / r  # eq. 4: negligible slip
    t_motor = thr * motor_torque_limit(
        kp.gear_ratio * omega_w, kp.motor_max_torque, kp.motor_max_power, kp.motor_max_speed
    )
    wheelbase = kp.lf + kp.lr
    weight = kp.mass_kg * g * math.cos(grade)
    fz_driven = weight * (2.0 * kp.drive_front * kp.lr + 2.0 * kp.drive_rear * kp.lf) / wheelbase
    f_drive = min(kp.gear_ratio * t_motor / r, mu * kp.tire_long_d * fz_driven)
    hold = min(1.0, abs(omega_w) / kp.brake_hold_speed)
    t_brake = 2.0 * brk * (kp.brake_nm_per_mpa_front + kp.brake_nm_per_mpa_rear) * hold
    f_brake = min(t_brake / r, mu * kp.tire_long_d * weight) * (1.0 if v >= 0 else -1.0)
    f_damp = 4.0 * kp.wheel_damping * omega_w / r
    v_air = v + headwind
    f_drag = 0.5 * kp.air_density_kgm3 * kp.drag_coefficient * kp.frontal_area_m2 * v_air * abs(v_air)
    f_roll = kp.rolling_resistance * weight * math.tanh(v / RR_SMOOTH_SPEED_MPS)
    m_eff = kp.mass_kg + 4.0 * kp.wheel_inertia / (r * r)
    return (f_drive - f_brake - f_damp - f_drag - f_roll - kp.mass_kg * g * math.sin(grade)) / m_eff


@njit(cache=True)
def swarm_speed_mse(gains, v_ref, a_ref, headwind, grade, mu, v0, kp, ts, h, tau_d, k_ff, brake_max):  # type: ignore[no-untyped-def]
    """Speed-tracking MSE [(m/s)^2] of each gain row ``[Kp, Ki, Kd]`` over the profile."""
    n_particles = gains.shape[0]
    n_steps = v_ref.shape[0]
    n_sub = max(1, int(round(ts / h)))
    dt = ts / n_sub
    cost = np.empty(n_particles)
    state = np.zeros(PID_STATE_SIZE)
    for p in range(n_particles):
        kp_, ki_, kd_ = gains[p, 0], gains[p, 1], gains[p, 2]
        state[:] = 0.0
        v, thr, brk = v0, 0.0, 0.0
        sq = 0.0
        for k in range(n_steps):
            e = v_ref[k] - v
            sq += e * e
            u = pid_update(state, e, a_ref[k], kp_, ki_, kd_, tau_d, k_ff, ts, -brake_max, 1.0)
            thr_cmd, brk_cmd = pedal_split(u, brake_max)
            for _ in range(n_sub):  # Heun's method
                a1 = _longitudinal_rate(v, thr, brk, headwind[k], grade[k], mu[k], kp)
                dthr1 = (thr_cmd - thr) / kp.throttle_tau
                dbrk1 = (brk_cmd - brk) / kp.brake_tau
                v_p, thr_p, brk_p = v + dt * a1, thr + dt * dthr1, brk + dt * dbrk1
                a2 = _longitudinal_rate(v_p, thr_p, brk_p, headwind[k], grade[k], mu[k], kp)
                v += 0.5 * dt * (a1 + a2)
                thr += 0.5 * dt * (dthr1 + (thr_cmd - thr_p) / kp.throttle_tau)
                brk += 0.5 * dt * (dbrk1 + (brk_cmd - brk_p) / kp.brake_tau)
        cost[p] = sq / n_steps if math.isfinite(sq) else np.inf
    return cost


class SpeedObjective:
    """``cost(X)`` for a swarm of gain rows, on one scenario's speed profile."""

    def __init__(
        self, car: VehicleParams, profile: SpeedProfile, pid: PIDSettings, ts: float, step_s: float = 0.01
    ) -> None:
        self.kp: KernelParams = kernel_params(car)
        self.profile, self.pid, self.ts, self.step_s = profile, pid, ts, step_s
        self.evaluations = 0
        self.brake_max = min(pid.brake_max_mpa, car.brake_max_pressure_mpa)

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        gains = np.atleast_2d(np.asarray(gains, dtype=float))
        self.evaluations += gains.shape[0]
        p = self.profile
        return swarm_speed_mse(
            gains,
            p.v_ref,
            p.a_ref,
            p.headwind,
            p.grade,
            p.mu,
            p.v0,
            self.kp,
            self.ts,
            self.step_s,
            self.pid.derivative_filter_s,
            self.pid.feedforward_gain,
            self.brake_max,
        )


def tune_pid(objective: SpeedObjective, settings: TuningSettings, rng: np.random.Generator, callback=None) -> PSOResult:  # type: ignore[no-untyped-def]
    """Run the chosen swarm on the objective; the result's ``best_x`` is ``[Kp, Ki, Kd]``."""
    variant = "improved" if settings.optimizer == "improved-pso" else "standard"
    return minimize(objective, settings.bounds, rng, settings.pso, variant, callback)
