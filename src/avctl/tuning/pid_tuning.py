"""The PID tuning objectives on the nonlinear longitudinal model (eq. 1-6).

The tuning model is the paper's, not the plant: one body, eq. 1 (drag with the wind along the
heading, rolling resistance, grade), the motor map and single gear (eq. 2-3), rigid wheels with
their inertia and damping (eq. 4 under its "negligible slip" assumption), traction and braking
capped by the Magic Formula's peak ``mu D F_z`` (eq. 5), the brakes of eq. 6 blended with
regeneration as the plant blends them, the same pedal lags as the plant, and the battery's energy
(eq. 2). The controller under test is the closed loop's own compiled law, in either PID mode. The
whole swarm is simulated in one compiled call, which reports each particle's speed error, jerk,
pedal reversals and energy; the objective weighs them (``comfort``) or takes the speed error alone
(``mse``, the paper's).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from avctl.config import check_positive
from avctl.control.pid import PID_STATE_SIZE, PIDSettings, lag_share, pedal_split, pid_update, production_step
from avctl.control.speed_planner import SpeedPlanner
from avctl.road.scenario import Scenario
from avctl.sim.metrics import PEDAL_DEADBAND
from avctl.tuning.pso import PSOResult, PSOSettings, minimize
from avctl.vehicle.dynamics import KernelParams, kernel_params
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.powertrain import battery_power, rigid_wheel_forces
from avctl.vehicle.road_load import drag_n, rolling_resistance_n

OBJECTIVES = ("comfort", "mse")


@dataclass(frozen=True)
class TuningSettings:
    """What `avctl tune-pid` searches and how."""

    optimizer: str = "improved-pso"
    """``improved-pso`` (eq. 17-19) or ``pso`` (constant coefficients)."""
    kp_bounds: tuple[float, float] = (0.25, 6.0)
    """Search range of Kp. [code] for the paper mode; see :meth:`for_mode`."""
    ki_bounds: tuple[float, float] = (0.001, 0.08)
    """Search range of Ki. [code]."""
    kd_bounds: tuple[float, float] = (0.1, 2.5)
    """Search range of Kd. [code]."""
    objective: str = "comfort"
    """``comfort`` (speed error, jerk, reversals, energy: :class:`ObjectiveWeights`) or ``mse``."""
    step_s: float = 0.01
    """Integration step of the longitudinal model [s]."""
    pso: PSOSettings = field(default_factory=PSOSettings)

    @classmethod
    def for_mode(cls, mode: str, **kwargs) -> TuningSettings:  # type: ignore[no-untyped-def]
        """Settings with the search ranges of the PID mode: the authors' code's for the paper's
        pedal-output PID; for the production law's acceleration output, Kp 0.05-5 1/s, Ki 0-2
        1/s^2, Kd 0-2 (a range a tenfold wider than the gains that track well)."""
        if mode == "production":
            kwargs = {"kp_bounds": (0.05, 5.0), "ki_bounds": (0.05, 2.0), "kd_bounds": (0.0, 2.0), **kwargs}
        return cls(**kwargs)

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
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


def speed_profile(
    scenario: Scenario,
    planner: SpeedPlanner,
    ts: float,
    mu: float = 1.0,
    preview_s: float = 0.0,
    filter_s: float = 0.0,
) -> SpeedProfile:
    """Sample the scenario's planned speed, wind and road along the reference's own progress, on a
    road of friction ``mu`` (the one the controller assumes).

    The car is assumed to be where the reference speed would have taken it (s from integrating
    v_ref); the wind's component along the path heading there is eq. 1's v_w. The feed-forward
    acceleration is the reference's, ``preview_s`` ahead and first-order filtered over
    ``filter_s`` (as the closed loop's speed control reads it).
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
    ahead = np.interp(t + preview_s + ts, t, v_ref) - np.interp(t + preview_s, t, v_ref)
    a_ref = ahead / ts if t.size > 1 else np.zeros_like(t)
    if filter_s > 0.0:
        share = lag_share(ts, filter_s)
        for k in range(1, a_ref.size):
            a_ref[k] = a_ref[k - 1] + (a_ref[k] - a_ref[k - 1]) * share
    return SpeedProfile(t, v_ref, a_ref, headwind, grade, np.full_like(t, mu), scenario.v0)


@njit(cache=True)
def _longitudinal_rate(v, thr, brk, headwind, grade, mu, params):  # type: ignore[no-untyped-def]
    """(dv/dt [m/s^2], battery power [W]) of the tuning model at speed ``v`` with actuator
    states ``thr``, ``brk``."""
    g = GRAVITY_MPS2
    r = params.wheel_radius
    wheelbase = params.lf + params.lr
    weight = params.mass_kg * g * math.cos(grade)
    fz_driven = weight * (2.0 * params.drive_front * params.lr + 2.0 * params.drive_rear * params.lf) / wheelbase
    grip = mu * params.tire_long_d
    f_drive, f_brake, t_motor = rigid_wheel_forces(v, thr, brk, grip * fz_driven, grip * weight, 1.0, params)
    f_damp = 4.0 * params.wheel_damping * v / (r * r)
    v_air = v + headwind
    f_drag = drag_n(v_air, params)
    f_roll = rolling_resistance_n(v, weight, params)
    m_eff = params.mass_kg + 4.0 * params.wheel_inertia / (r * r)
    rate = (f_drive - f_brake - f_damp - f_drag - f_roll - params.mass_kg * g * math.sin(grade)) / m_eff
    power = battery_power(t_motor, params.gear_ratio * v / r, params.motor_efficiency)
    return rate, power


# Columns of :func:`swarm_outcomes`.
SPEED_MSE, JERK_RMS, REVERSALS, ENERGY_WH, DISTANCE_M = range(5)


@njit(cache=True)
def swarm_outcomes(gains, v_ref, a_ref, headwind, grade, mu, v0, params, ts, h, law, paper_mode):  # type: ignore[no-untyped-def]
    """Per gain row ``[Kp, Ki, Kd]``: speed MSE [(m/s)^2], RMS jerk [m/s^3], pedal reversals,
    battery energy [Wh] and distance [m] over the profile (columns ``SPEED_MSE`` ...).

    The controller is the closed loop's own compiled law (paper or production mode; the model's
    car is also the pedal map's); jerk and reversals are counted at the controller's samples,
    as the run metrics count them (:mod:`avctl.sim.metrics`).
    """
    n_particles = gains.shape[0]
    n_steps = v_ref.shape[0]
    n_sub = max(1, int(round(ts / h)))
    dt = ts / n_sub
    out = np.empty((n_particles, 5))
    state = np.zeros(PID_STATE_SIZE)
    tau_d, k_ff, brake_max = law[0], law[1], law[9]
    for p in range(n_particles):
        kp_, ki_, kd_ = gains[p, 0], gains[p, 1], gains[p, 2]
        for i in range(state.shape[0]):
            state[i] = 0.0
        v, thr, brk, energy, dist = v0, 0.0, 0.0, 0.0, 0.0
        sq, jerk_sq, a_prev, last_pedal, reversals = 0.0, 0.0, 0.0, 0.0, 0
        for k in range(n_steps):
            e = v_ref[k] - v
            sq += e * e
            if paper_mode:
                u = pid_update(state, e, a_ref[k], kp_, ki_, kd_, tau_d, k_ff, ts, -brake_max, 1.0)
                thr_cmd, brk_cmd = pedal_split(u, brake_max)
            else:
                thr_cmd, brk_cmd, _ = production_step(
                    state, e, v_ref[k], a_ref[k], v, grade[k], kp_, ki_, kd_, law, ts, params, math.nan
                )
            pedal = (
                1.0 if thr_cmd > PEDAL_DEADBAND else (-1.0 if brk_cmd > PEDAL_DEADBAND * params.brake_max_mpa else 0.0)
            )
            if pedal != 0.0:
                if last_pedal != 0.0 and pedal != last_pedal:
                    reversals += 1
                last_pedal = pedal
            for i in range(n_sub):  # Heun's method
                a1, p1 = _longitudinal_rate(v, thr, brk, headwind[k], grade[k], mu[k], params)
                if i == 0:  # the sample instant: jerk of what an accelerometer feels
                    a_now = a1 + GRAVITY_MPS2 * math.sin(grade[k])
                    if k > 0:
                        jerk_sq += ((a_now - a_prev) / ts) ** 2
                    a_prev = a_now
                dthr1 = (thr_cmd - thr) / params.throttle_tau
                dbrk1 = (brk_cmd - brk) / params.brake_tau
                v_p, thr_p, brk_p = v + dt * a1, thr + dt * dthr1, brk + dt * dbrk1
                a2, p2 = _longitudinal_rate(v_p, thr_p, brk_p, headwind[k], grade[k], mu[k], params)
                dist += 0.5 * dt * (v + v_p)
                v += 0.5 * dt * (a1 + a2)
                thr += 0.5 * dt * (dthr1 + (thr_cmd - thr_p) / params.throttle_tau)
                brk += 0.5 * dt * (dbrk1 + (brk_cmd - brk_p) / params.brake_tau)
                energy += 0.5 * dt * (p1 + p2)
        ok = math.isfinite(sq) and math.isfinite(v)
        out[p, SPEED_MSE] = sq / n_steps if ok else np.inf
        out[p, JERK_RMS] = math.sqrt(jerk_sq / max(n_steps - 1, 1)) if ok else np.inf
        out[p, REVERSALS] = reversals
        out[p, ENERGY_WH] = energy / 3600.0 if ok else np.inf
        out[p, DISTANCE_M] = dist
    return out


@dataclass(frozen=True)
class ObjectiveWeights:
    """The comfort objective: ``J = speed_mse / mse_scale + (jerk_rms / jerk_scale)^2 + reversal_weight
    x reversals per minute + energy_wh_per_km / energy_scale``, each term 1 at a value one would call
    just acceptable (the reference values of issue 13's targets), so that none dominates by its units.
    """

    mse_scale_mps2: float = 0.01
    """Speed MSE counted as 1 [(m/s)^2]; half the paper's lane-change figure."""
    jerk_scale_mps3: float = 1.0
    """RMS longitudinal jerk counted as 1 [m/s^3]; a comfortable ride stays below it."""
    reversal_weight_per_min: float = 0.1
    """Cost of one throttle-brake reversal per minute [-]."""
    energy_scale_wh_per_km: float = 200.0
    """Battery energy counted as 1 [Wh/km]; a mid-size EV's consumption on mixed roads."""

    def __post_init__(self) -> None:
        check_positive(self, "mse_scale_mps2", "jerk_scale_mps3", "energy_scale_wh_per_km")
        if not self.reversal_weight_per_min >= 0:
            raise ValueError(f"reversal_weight_per_min must be >= 0, got {self.reversal_weight_per_min}")

    def cost(self, outcomes: np.ndarray, duration_s: float) -> np.ndarray:
        """The objective of each row of :func:`swarm_outcomes`."""
        km = np.maximum(outcomes[:, DISTANCE_M], 1.0) / 1000.0
        return (
            outcomes[:, SPEED_MSE] / self.mse_scale_mps2
            + (outcomes[:, JERK_RMS] / self.jerk_scale_mps3) ** 2
            + self.reversal_weight_per_min * outcomes[:, REVERSALS] / (duration_s / 60.0)
            + outcomes[:, ENERGY_WH] / km / self.energy_scale_wh_per_km
        )


class SpeedObjective:
    """``cost(X)`` for a swarm of gain rows, on one scenario's speed profile.

    ``kind="comfort"`` (default) is :class:`ObjectiveWeights`' sum over speed error, jerk,
    reversals and energy; ``kind="mse"`` the paper's speed MSE alone. :meth:`outcomes` gives the
    separate figures (for Pareto fronts and reports).
    """

    def __init__(
        self,
        car: VehicleParams,
        profile: SpeedProfile,
        pid: PIDSettings,
        ts: float,
        step_s: float = 0.01,
        kind: str = "comfort",
        weights: ObjectiveWeights | None = None,
    ) -> None:
        if kind not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {kind!r}")
        self.kernel: KernelParams = kernel_params(car)
        self.profile, self.pid, self.ts, self.step_s = profile, pid, ts, step_s
        self.kind, self.weights = kind, weights or ObjectiveWeights()
        self.evaluations = 0
        brake_max = min(pid.brake_max_mpa, car.brake_max_pressure_mpa)
        self.law = dataclasses.replace(pid, brake_max_mpa=brake_max).law()

    @property
    def duration_s(self) -> float:
        return float(self.profile.t.size * self.ts)

    def outcomes(self, gains: np.ndarray) -> np.ndarray:
        """:func:`swarm_outcomes` of each gain row (counted as evaluations)."""
        gains = np.atleast_2d(np.asarray(gains, dtype=float))
        self.evaluations += gains.shape[0]
        p = self.profile
        return swarm_outcomes(
            gains, p.v_ref, p.a_ref, p.headwind, p.grade, p.mu, p.v0, self.kernel, self.ts, self.step_s,
            self.law, self.pid.mode == "paper",
        )  # fmt: skip

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        out = self.outcomes(gains)
        if self.kind == "mse":
            return out[:, SPEED_MSE]
        return self.weights.cost(out, self.duration_s)


class SummedObjective:
    """Several scenarios' objectives as one: the sum of their costs, for one set of gains that
    serves every scenario (each part is scaled per its own duration and distance already)."""

    def __init__(self, parts: list[SpeedObjective]) -> None:
        self.parts = parts

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        return np.sum([part(gains) for part in self.parts], axis=0)


def tune_pid(  # type: ignore[no-untyped-def]
    objective: SpeedObjective | SummedObjective, settings: TuningSettings, rng: np.random.Generator, callback=None
) -> PSOResult:
    """Run the chosen swarm on the objective; the result's ``best_x`` is ``[Kp, Ki, Kd]``."""
    variant = "improved" if settings.optimizer == "improved-pso" else "standard"
    return minimize(objective, settings.bounds, rng, settings.pso, variant, callback)
