"""CommonRoad's vehicle models as independent plants (``pip install avctl[commonroad]``).

``--plant commonroad-mb`` runs the 29-state multibody model with Pacejka tyres, ``--plant
commonroad-std`` the single-track drift model, both from TU Munich's ``commonroad-vehicle-models``
(import name ``vehiclemodels``; BMW 320i, vehicle 2, by default). Neither was written by us, so a
controller cannot overfit it unnoticed.

Their inputs are the steering-angle rate and the longitudinal acceleration, which they clip
themselves (0.4 rad/s steering rate for the BMW). Our commands reach them honestly:

* the steering-angle command goes through our steering actuator (first-order lag, rate limit) and
  becomes the steering rate ``(delta_cmd - delta) / tau``;
* the pedals go through our pedal lags, motor map and gear (eq. 2-3) and brakes (eq. 6, with our
  ABS acting on their wheel slips), each capped by the tyres' grip, to a tractive force; our drag
  with the relative wind (eq. 1) and rolling resistance are subtracted, and the net force over their
  mass is their acceleration input;
* our crosswind side force and yaw moment, and the road bank's gravity component ``m g sin(bank)``,
  are added to their equations (lateral velocity and yaw rate derivatives), since their inputs
  have no room for them.

Road friction scales their tyres' peak friction (Pacejka's lambda_mu on p_dx1 and p_dy1, their data
taken as measured at mu = 1); the cornering stiffness stays, as in our tyre.

Their limits, as measured here: the multibody car rolls about 10 deg near 1 g and lifts its inner
wheels, and their tyre model is not clamped at negative vertical load, so a lifted wheel's side
force turns around; their tyres ignore road friction unless scaled (above).

Measurements are what our plant gives; the axle lateral forces and mean slip angles the RLS takes
come from their tyre model at the current state (:func:`_mb_tyres`, :func:`_std_tyres` restate the
lines of their dynamics that compute them). Integration is classic RK4 at the plant step (1 ms); a
non-finite state is a :class:`~avctl.errors.DivergenceError`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Literal

import numpy as np

from avctl.errors import ConfigError, DivergenceError
from avctl.vehicle.aero import aero_forces
from avctl.vehicle.brakes import abs_factor
from avctl.vehicle.dynamics import kernel_params
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.plant import Command, Environment, Measurement, PlantSettings, noisy
from avctl.vehicle.powertrain import battery_power, rigid_wheel_forces
from avctl.vehicle.road_load import rolling_resistance_n

Model = Literal["mb", "std"]

# State indices of the two models (their documentation's x1.. numbering minus one).
X, Y, DELTA, VX, PSI, R = 0, 1, 2, 3, 4, 5
MB_VY = 10  # multibody: lateral velocity of the sprung mass
MB_WHEELS = slice(23, 27)  # multibody: the four wheel spin speeds
STD_WHEELS = slice(7, 9)  # single track drift: front and rear wheel spin speeds
MB_KINEMATIC_SPEED = 0.1  # multibody: below this speed it integrates a kinematic model [m/s]
STD_BETA = 6  # single track drift: side slip at the CG (v is the speed, not v_x)


def _load(model: Model, vehicle_id: int):  # type: ignore[no-untyped-def]
    try:
        from vehiclemodels import parameters_vehicle1, parameters_vehicle2, parameters_vehicle3
        from vehiclemodels.init_mb import init_mb
        from vehiclemodels.init_std import init_std
        from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb
        from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std
    except ImportError:
        raise ConfigError(
            "the CommonRoad plants need commonroad-vehicle-models: pip install 'avctl[commonroad]'"
        ) from None
    params = {
        1: parameters_vehicle1.parameters_vehicle1,
        2: parameters_vehicle2.parameters_vehicle2,
        3: parameters_vehicle3.parameters_vehicle3,
    }
    if vehicle_id not in params:
        raise ConfigError(f"plant.commonroad_vehicle: CommonRoad's cars are vehicles 1-3, got {vehicle_id}")
    p = params[vehicle_id]()
    if model == "mb":
        return p, init_mb, vehicle_dynamics_mb
    return p, init_std, vehicle_dynamics_std


def _lateral(kappa: float, alpha: float, gamma: float, f_z: float, tire: Any) -> float:
    """Their combined-slip lateral tyre force (``tire_model``), in their sign convention."""
    from vehiclemodels.utils import tire_model

    f0_y, mu_y = tire_model.formula_lateral(alpha, gamma, f_z, tire)
    return float(tire_model.formula_lateral_comb(kappa, alpha, gamma, mu_y, f_z, f0_y, tire))


def _mb_ground_speeds(x: np.ndarray, p: Any) -> list[float]:
    """The multibody model's four wheels' forward ground speeds (LF, RF, LR, RR), as its dynamics
    compute them (the steered front wheels see the CG's lateral speed too)."""
    r, delta = x[R], x[DELTA]
    lateral = (x[MB_VY] + p.a * r) * math.sin(delta)
    return [
        (x[VX] + 0.5 * p.T_f * r) * math.cos(delta) + lateral,
        (x[VX] - 0.5 * p.T_f * r) * math.cos(delta) + lateral,
        x[VX] + 0.5 * p.T_r * r,
        x[VX] - 0.5 * p.T_r * r,
    ]


def _std_ground_speeds(x: np.ndarray, p: Any) -> list[float]:
    """The single-track drift model's front and rear wheels' forward ground speeds."""
    v, beta, r, delta = x[VX], x[STD_BETA], x[R], x[DELTA]
    front = v * math.cos(beta) * math.cos(delta) + (v * math.sin(beta) + p.a * r) * math.sin(delta)
    return [front, v * math.cos(beta)]


def _mb_tyres(x: np.ndarray, p: Any) -> tuple[float, float, float, float]:
    """Front and rear axle lateral forces (wheel axes) and mean slip angles of the multibody model
    at state ``x``, computed as ``vehicle_dynamics_mb`` does (vertical loads from the tyre
    deflections, slips, camber from the suspension travel). Slip angles in our sign (theirs is
    the opposite); the forces' sign is the same."""
    if abs(x[VX]) < MB_KINEMATIC_SPEED:
        return 0.0, 0.0, 0.0, 0.0
    r, delta = x[R], x[DELTA]
    half_f, half_r = 0.5 * p.T_f, 0.5 * p.T_r
    axles = (
        # roll angle and z of the unsprung mass, half track, lateral speed of the contact, pitch arm
        (x[13], x[16], half_f, x[10] + p.a * r - x[14] * (p.R_w - x[16]), p.a, x[23:25], p.D_f, p.E_f, True),
        (x[18], x[21], half_r, x[10] - p.b * r - x[19] * (p.R_w - x[21]), -p.b, x[25:27], p.D_r, p.E_r, False),
    )
    ground = _mb_ground_speeds(x, p)
    out = []
    for i, (roll_u, z_u, half, v_lat, arm, omegas, d_cam, e_cam, steered) in enumerate(axles):
        force, alphas = 0.0, []
        for j, side in enumerate((1.0, -1.0)):  # left, right
            f_z = (z_u + p.R_w * (math.cos(roll_u) - 1.0) - side * half * math.sin(roll_u)) * p.K_zt
            v_long = x[VX] + side * half * r
            u_w = max(ground[2 * i + j], 0.0)
            kappa = 1.0 - p.R_w * omegas[j] / u_w if u_w > 0 else 0.0
            alpha = math.atan(v_lat / v_long) - (delta if steered else 0.0)
            z_s = (
                (p.h_s - p.R_w + z_u - x[11]) / math.cos(x[6])
                - p.h_s
                + p.R_w
                + arm * x[8]
                + side * 0.5 * (x[6] - roll_u) * 2 * half
            )
            gamma = x[6] + side * (d_cam * z_s + e_cam * z_s**2)
            force += _lateral(kappa, alpha, gamma, f_z, p.tire)
            alphas.append(-alpha)
        out.append((force, 0.5 * (alphas[0] + alphas[1])))
    (fy_f, a_f), (fy_r, a_r) = out
    return fy_f, fy_r, a_f, a_r


def _std_tyres(x: np.ndarray, accel: float, p: Any) -> tuple[float, float, float, float]:
    """The same for the single-track drift model (``vehicle_dynamics_std``): one tyre per axle,
    loads shifted by the acceleration input, no camber."""
    v_min = 0.1
    if x[VX] <= v_min:
        return 0.0, 0.0, 0.0, 0.0
    v, beta, r, delta = x[VX], x[STD_BETA], x[R], x[DELTA]
    lf, lr, g = p.a, p.b, 9.81
    alpha_f = math.atan((v * math.sin(beta) + r * lf) / (v * math.cos(beta))) - delta
    alpha_r = math.atan((v * math.sin(beta) - r * lr) / (v * math.cos(beta)))
    f_zf = p.m * (-accel * p.h_s + g * lr) / (lr + lf)
    f_zr = p.m * (accel * p.h_s + g * lf) / (lr + lf)
    u_wf, u_wr = _std_ground_speeds(x, p)
    s_f = 1.0 - p.R_w * x[7] / max(u_wf, v_min)
    s_r = 1.0 - p.R_w * x[8] / max(u_wr, v_min)
    return _lateral(s_f, alpha_f, 0.0, f_zf, p.tire), _lateral(s_r, alpha_r, 0.0, f_zr, p.tire), -alpha_f, -alpha_r


@functools.lru_cache(maxsize=4)
def _sheet(vehicle_id: int):  # type: ignore[no-untyped-def]
    """CommonRoad's parameters of car ``vehicle_id``, read only: loading them (omegaconf) takes
    0.13 s, twice a CommonRoad run. A plant gets its own copy (:func:`_load`)."""
    return _load("std", vehicle_id)[0]


def outline(vehicle_id: int = 2) -> tuple[float, float]:
    """The length and width of CommonRoad's car ``vehicle_id`` [m] (the rectangle its solution
    checker collides, centred on the solution's reference point)."""
    p = _sheet(vehicle_id)
    return float(p.l), float(p.w)


def rear_axle_distance(vehicle_id: int = 2) -> float:
    """The distance from the reference point of CommonRoad's car ``vehicle_id`` to its rear axle
    [m] (``b``): its kinematic model's states move the rear axle, their position lies this far
    ahead of it along the orientation (``commonroad_dc.feasibility.vehicle_dynamics``)."""
    return float(_sheet(vehicle_id).b)


def wheelbase(vehicle_id: int = 2) -> float:
    """The wheelbase of CommonRoad's car ``vehicle_id`` [m]."""
    p = _sheet(vehicle_id)
    return float(p.a + p.b)


ORIENTATION_TOLERANCE_RAD, POSITION_TOLERANCE_M = 0.03, 0.02
"""How far CommonRoad's feasibility test lets a step's simulated orientation and position miss the
next state (``commonroad_dc.feasibility``'s defaults)."""


def single_track_steering(vehicle_id: int, dt: float, v: np.ndarray, r: np.ndarray, beta: np.ndarray,
                          accel: np.ndarray, r_dot: np.ndarray, beta_dot: np.ndarray) -> np.ndarray:  # fmt: skip
    """The road-wheel angle [rad] with which CommonRoad's single-track model of car ``vehicle_id``
    (``vehiclemodels``' ``vehicle_dynamics_st``: linear tyres, load transfer by ``accel``) turns as
    a state of speed ``v``, yaw rate ``r`` and side slip ``beta`` does at the rates ``r_dot`` and
    ``beta_dot`` over a step of ``dt``: both its equations are linear in the angle, and so are the
    misses they make over the step, of the orientation (``dt^2 / 2`` times the yaw acceleration's)
    and of the position across the heading (``v dt^2`` times half the slip rate's and a sixth of
    ``dt`` the yaw acceleration's); the least squares of the two, each against the feasibility
    test's tolerance. NaN below the model's 0.1 m/s (kinematic there)."""
    p = _sheet(vehicle_id)
    g, mu, c = 9.81, float(p.tire.p_dy1), -float(p.tire.p_ky1) / float(p.tire.p_dy1)
    lf, lr, h, m, iz = float(p.a), float(p.b), float(p.h_s), float(p.m), float(p.I_z)
    wheelbase = lf + lr
    v = np.asarray(v, dtype=float)
    fast = v >= 0.1
    vs = np.where(fast, v, 1.0)
    front, rear = c * (g * lr - accel * h), c * (g * lf + accel * h)  # the axles' load-scaled stiffness
    # r_dot = a_r delta + b_r, beta_dot = a_b delta + b_b (vehicle_dynamics_st, v >= 0.1 m/s).
    a_r = mu * m / (iz * wheelbase) * lf * front
    b_r = -mu * m / (vs * iz * wheelbase) * (lf**2 * front + lr**2 * rear) * r + mu * m / (iz * wheelbase) * (
        lr * rear - lf * front) * beta  # fmt: skip
    a_b = mu / (vs * wheelbase) * front
    b_b = (mu / (vs**2 * wheelbase) * (rear * lr - front * lf) - 1.0) * r
    b_b -= mu / (vs * wheelbase) * (rear + front) * beta
    # Each miss as (slope in delta, value at delta = 0), over its tolerance.
    turn = 0.5 * dt**2 / ORIENTATION_TOLERANCE_RAD
    psi_a, psi_b = turn * a_r, turn * (b_r - r_dot)
    lat = vs * dt**2 / POSITION_TOLERANCE_M
    pos_a = lat * (0.5 * a_b + dt / 6.0 * a_r)
    pos_b = lat * (0.5 * (b_b - beta_dot) + dt / 6.0 * (b_r - r_dot))
    delta = -(psi_a * psi_b + pos_a * pos_b) / (psi_a**2 + pos_a**2)
    return np.where(fast, delta, np.nan)


@dataclasses.dataclass(frozen=True)
class DeclaredLimits:
    """What CommonRoad's car ``vehicle_id`` can do by its data sheet: the bounds its vehicle models
    clip their inputs and states to, which the solution checker's feasibility test reconstructs a
    solution's inputs within (``commonroad_dc.feasibility``)."""

    steer_max_rad: float
    """Road-wheel angle bound [rad]."""
    steer_rate_max_rad_s: float
    """Steering-angle rate bound [rad/s] (0.4 for each of the three cars)."""
    accel_max_mps2: float
    """Acceleration and deceleration bound [m/s^2]."""
    accel_switch_mps: float
    """Above this speed the positive acceleration bound falls as ``accel_max v_switch / v``: the
    engine's power [m/s]."""
    speed_max_mps: float
    """Top speed [m/s]."""

    def scaled(self, share: float) -> DeclaredLimits:
        """The bounds times ``share`` (the speed where the acceleration bound starts to fall kept)."""
        return dataclasses.replace(
            self, steer_max_rad=self.steer_max_rad * share, steer_rate_max_rad_s=self.steer_rate_max_rad_s * share,
            accel_max_mps2=self.accel_max_mps2 * share, speed_max_mps=self.speed_max_mps * share,
        )  # fmt: skip

    def accel_bound_mps2(self, speed_mps: np.ndarray | float) -> np.ndarray:
        """The positive acceleration bound at ``speed_mps`` [m/s^2] (vehiclemodels' acceleration
        constraint)."""
        v = np.maximum(np.asarray(speed_mps, dtype=float), self.accel_switch_mps)
        return self.accel_max_mps2 * self.accel_switch_mps / v


def declared_limits(vehicle_id: int = 2) -> DeclaredLimits:
    """The data sheet's bounds of CommonRoad's car ``vehicle_id`` (:class:`DeclaredLimits`)."""
    p = _sheet(vehicle_id)
    return DeclaredLimits(float(p.steering.max), float(p.steering.v_max), float(p.longitudinal.a_max),
                          float(p.longitudinal.v_switch), float(p.longitudinal.v_max))  # fmt: skip


def controller_view(car: VehicleParams, vehicle_id: int = 2) -> VehicleParams:
    """Our vehicle parameters with the CommonRoad car's mass, inertia, geometry and steering limits:
    what the controllers know of the car they drive (its data sheet)."""
    p = _sheet(vehicle_id)
    return dataclasses.replace(
        car,
        mass_kg=float(p.m),
        yaw_inertia_kgm2=float(p.I_z),
        cg_to_front_axle_m=float(p.a),
        cg_to_rear_axle_m=float(p.b),
        wheel_radius_m=float(p.R_w),
        steer_max_rad=min(car.steer_max_rad, float(p.steering.max)),
        steer_rate_max_rad_s=min(car.steer_rate_max_rad_s, float(p.steering.v_max)),
    )


class CommonRoadPlant:
    """A CommonRoad vehicle model behind our plant interface."""

    def __init__(
        self,
        car: VehicleParams,
        settings: PlantSettings | None = None,
        rng: np.random.Generator | None = None,
        model: Model = "mb",
        vehicle_id: int = 2,
    ) -> None:
        self.model = model
        self.p, self._init, self._f = _load(model, vehicle_id)
        self.params = controller_view(car, vehicle_id)
        self.settings = settings or PlantSettings()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.kernel = kernel_params(self.params)  # our powertrain, brake and aero numbers
        self.m = float(self.p.m)
        self.t = 0.0
        self.x = np.zeros(29 if model == "mb" else 9)
        # Our actuator states, throttle [0..1] and brake pressure [MPa], and the battery energy [J].
        self.pedals = np.zeros(3)
        self._u = Command()
        self._env = Environment()
        self._truth: Measurement | None = None
        self._p_mu: dict[float, Any] = {}

    # ---- the pieces of our command path ---------------------------------------------------------

    def _speeds(self, x: np.ndarray) -> tuple[float, float]:
        """(v_x, v_y) at the CG in body axes."""
        if self.model == "mb":
            return float(x[VX]), float(x[MB_VY])
        v, beta = float(x[VX]), float(x[STD_BETA])
        return v * math.cos(beta), v * math.sin(beta)

    def _inputs(self, x: np.ndarray, pedals: np.ndarray, cmd: Command, env: Environment) -> tuple[list[float], tuple]:
        """Their inputs (steering rate, acceleration) and our aero forces, at state ``x``."""
        kernel, car = self.kernel, self.params
        vx, vy = self._speeds(x)
        steer_cmd = min(max(cmd.steer_rad, -car.steer_max_rad), car.steer_max_rad)
        rate = min(
            max((steer_cmd - x[DELTA]) / car.steer_time_constant_s, -car.steer_rate_max_rad_s), car.steer_rate_max_rad_s
        )
        weight = self.m * GRAVITY_MPS2 * math.cos(env.grade_rad)
        grip = env.mu * kernel.tire_long_d * weight
        abs_share = self._abs(x, vx) if pedals[1] > 0.0 else 1.0
        f_drive, f_brake, t_motor = rigid_wheel_forces(
            vx, pedals[0], max(pedals[1], 0.0), grip, grip, abs_share, kernel
        )
        fxa, fya, mza = aero_forces(vx, vy, float(x[PSI]), env.wind_x_mps, env.wind_y_mps, kernel)
        f_roll = rolling_resistance_n(vx, weight, kernel)
        accel = (f_drive - f_brake + fxa - f_roll) / self.m - GRAVITY_MPS2 * math.sin(env.grade_rad)
        return [rate, accel], (fya, mza, t_motor)

    def _abs(self, x: np.ndarray, vx: float) -> float:
        """Our ABS on their wheels: the share of the brake force let through. Each wheel's ABS acts
        on its own braking slip (their models have none, and a locked wheel stays locked in their
        clamp); their single acceleration input spreads the brake torque over the wheels by
        ``T_sb``, so the force let through is each wheel's share times its ABS factor. A wheel
        lifted in a hard turn locks and loses its share; the others keep braking."""
        if not self.params.brake_abs or vx < 1.0:
            return 1.0
        p, (start, full) = self.p, (self.params.brake_abs_slip_start, self.params.brake_abs_slip_full)
        mu = float(self._env.mu)
        if self.model == "mb":
            ground, wheels = _mb_ground_speeds(x, p), x[MB_WHEELS]
            shares = [0.5 * p.T_sb, 0.5 * p.T_sb, 0.5 * (1 - p.T_sb), 0.5 * (1 - p.T_sb)]
        else:
            ground, wheels, shares = _std_ground_speeds(x, p), x[STD_WHEELS], [p.T_sb, 1 - p.T_sb]
        return sum(
            share * abs_factor(-(1.0 - omega * float(p.R_w) / max(u, 0.5)), mu, start, full)
            for omega, u, share in zip(wheels, ground, shares, strict=True)
        )

    def _rhs(self, x: np.ndarray, pedals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        car, cmd, env = self.params, self._u, self._env
        u, (fya, mza, t_motor) = self._inputs(x, pedals, cmd, env)
        f = np.asarray(self._f(list(x), u, self._road_params()), dtype=float)
        # Our crosswind enters their equations as a side force and a yaw moment, and the road's bank
        # as gravity's component along the body's lateral axis (positive bank: downhill to the left).
        fya += self.m * GRAVITY_MPS2 * math.sin(env.bank_rad)
        if self.model == "mb":
            f[MB_VY] += fya / float(self.p.m_s)
        elif x[VX] > 0.1:
            f[STD_BETA] += fya * math.cos(x[STD_BETA]) / (self.m * x[VX])
        f[R] += mza / float(self.p.I_z)
        thr = min(max(cmd.throttle, 0.0), 1.0)
        brk = min(max(cmd.brake_mpa, 0.0), car.brake_max_pressure_mpa)
        omega_m = self.kernel.gear_ratio * self._speeds(x)[0] / self.kernel.wheel_radius
        dp = np.array(
            [
                (thr - pedals[0]) / car.throttle_time_constant_s,
                (brk - pedals[1]) / car.brake_time_constant_s,
                battery_power(t_motor, omega_m, car.motor_efficiency),
            ]
        )
        return f, dp

    def _road_params(self) -> Any:
        """Their parameters with the tyres' peak friction scaled to the road's mu (cached per mu)."""
        mu = float(self._env.mu)
        if mu not in self._p_mu:
            tire = dataclasses.replace(self.p.tire, p_dx1=self.p.tire.p_dx1 * mu, p_dy1=self.p.tire.p_dy1 * mu)
            self._p_mu[mu] = dataclasses.replace(self.p, tire=tire)
        return self._p_mu[mu]

    # ---- the plant interface ---------------------------------------------------------------------

    def reset(
        self,
        x_m: float = 0.0,
        y_m: float = 0.0,
        psi_rad: float = 0.0,
        speed_mps: float = 0.0,
        t: float = 0.0,
        yaw_rate_rad_s: float = 0.0,
        sideslip_rad: float = 0.0,
    ) -> None:
        state = [x_m, y_m, 0.0, speed_mps, psi_rad, yaw_rate_rad_s, sideslip_rad]
        self.x = np.asarray(self._init(state, self.p), dtype=float)
        self.pedals[:] = 0.0
        self._truth = None
        self.t = t

    def advance(self, command: Command, env: Environment, dt: float) -> None:
        self._u, self._env, self._truth = command, env, None
        n = max(1, round(dt / self.settings.step_s))
        h = dt / n
        x, pd = self.x, self.pedals
        for _ in range(n):
            k1, q1 = self._rhs(x, pd)
            k2, q2 = self._rhs(x + 0.5 * h * k1, pd + 0.5 * h * q1)
            k3, q3 = self._rhs(x + 0.5 * h * k2, pd + 0.5 * h * q2)
            k4, q4 = self._rhs(x + h * k3, pd + h * q3)
            x_new = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            p_new = pd + h / 6.0 * (q1 + 2 * q2 + 2 * q3 + q4)
            if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(p_new))):
                self.x, self.pedals = x, pd
                raise DivergenceError(f"CommonRoad {self.model} plant diverged at t = {self.t:.3f} s", self.t, x.copy())
            x, pd = x_new, p_new
            if self.model == "mb" and x[VX] < MB_KINEMATIC_SPEED:
                # Below 0.1 m/s the multibody model runs its kinematic branch, which leaves the wheel
                # speeds alone; keep them rolling with the car, or the full model takes over with
                # locked wheels (slip 1) and throws the car back below the threshold, for ever.
                x[MB_WHEELS] = max(x[VX], 0.0) / float(self.p.R_w)
            self.t += h
        self.x, self.pedals = x, pd

    def true_measurement(self) -> Measurement:
        """The measurement without noise (cached until the state changes)."""
        if self._truth is None:
            self._truth = self._measure_truth()
        return self._truth

    def _measure_truth(self) -> Measurement:
        x, car = self.x, self.params
        vx, vy = self._speeds(x)
        f, _ = self._rhs(x, self.pedals)
        r = float(x[R])
        if self.model == "mb":
            vy_dot = float(f[MB_VY])
        else:
            v, beta = float(x[VX]), float(x[STD_BETA])
            vy_dot = f[VX] * math.sin(beta) + v * math.cos(beta) * f[STD_BETA]
        vx_dot = float(f[VX]) if self.model == "mb" else f[VX] * math.cos(x[STD_BETA]) - vy * f[STD_BETA]
        ay = vy_dot + r * vx
        ax = vx_dot - r * vy
        u, (_, _, t_motor) = self._inputs(x, self.pedals, self._u, self._env)
        p = self._road_params()
        if self.model == "mb":
            fy_front, fy_rear, alpha_f, alpha_r = _mb_tyres(x, p)
        else:
            from vehiclemodels.utils.acceleration_constraints import acceleration_constraints

            fy_front, fy_rear, alpha_f, alpha_r = _std_tyres(
                x, acceleration_constraints(x[VX], u[1], p.longitudinal), p
            )
        omega_m = self.kernel.gear_ratio * vx / self.kernel.wheel_radius
        return Measurement(
            t=self.t,
            x_m=float(x[X]),
            y_m=float(x[Y]),
            psi_rad=float(x[PSI]),
            vx_mps=vx,
            vy_mps=vy,
            r_rad_s=r,
            ax_mps2=float(ax),
            ay_mps2=float(ay),
            delta_rad=float(x[DELTA]),
            fy_front_n=float(fy_front),
            fy_rear_n=float(fy_rear),
            alpha_front_rad=alpha_f,
            alpha_rear_rad=alpha_r,
            motor_torque_nm=float(t_motor),
            battery_current_a=float(battery_power(t_motor, omega_m, car.motor_efficiency)) / car.battery_voltage_v,
        )

    def measure(self) -> Measurement:
        m = self.true_measurement()
        return noisy(m, self.settings, self.rng) if self.settings.noise else m

    def diagnostics(self) -> dict[str, Any]:
        """Actuator states; the true stiffness is not exposed by these models (NaN in the log)."""
        return {
            "throttle": float(self.pedals[0]),
            "brake_mpa": float(self.pedals[1]),
            "cf_true_n_rad": float("nan"),
            "cr_true_n_rad": float("nan"),
            "battery_energy_j": float(self.pedals[2]),
        }
