"""Planar two-track vehicle dynamics: the pure function ``f(x, u, env, p) -> x_dot`` and RK4.

State (:class:`State`): ground position X, Y and yaw psi; body velocities v_x, v_y and yaw rate r; the
four wheel spin speeds; the four transient longitudinal slips (relaxation-length tyre model); the
two lagged accelerations that drive the quasi-static load transfer; the road-wheel angle and the
throttle and brake actuator states; the battery energy drawn since the start (for the energy metric).

Why transient longitudinal slip: with the steady slip ``(omega R - v) / v`` a wheel's spin mode has
the time constant ``I_w v / (R^2 C_kappa)``, 0.1 ms at 1 m/s, far too stiff for a 1 ms step. The
relaxation-length model (Pacejka, *Tyre and Vehicle Dynamics*, ch. 7),
``sigma dkappa/dt + |v| kappa = omega R - v``, has the same steady state and replaces that mode by a
~40 Hz wheel-tyre oscillation that RK4 at 1 ms resolves at any speed, standstill included
(``|v|`` is regularised below ``tire_low_speed_m_s``).

Inputs ``u``: throttle command [0, 1], brake pressure command [MPa], road-wheel angle command [rad].
Environment ``env`` (:class:`Env`): road mu, grade [rad] (positive uphill), bank [rad] (positive when
the road slopes down to the car's left), the air's ground velocity [m/s].
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from avctl.vehicle.aero import aero_forces
from avctl.vehicle.brakes import MPA_TO_PA, abs_factor, brake_torque_on_wheel, brake_torque_per_pa
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.powertrain import battery_power, brake_blend, motor_torque_limit
from avctl.vehicle.road_load import rolling_resistance_n
from avctl.vehicle.tire import combined_forces, peak_argument


class State(IntEnum):
    """State indices."""

    X = 0
    Y = 1
    PSI = 2
    VX = 3
    VY = 4
    R = 5
    OMEGA_FL = 6
    OMEGA_FR = 7
    OMEGA_RL = 8
    OMEGA_RR = 9
    KAPPA_FL = 10
    KAPPA_FR = 11
    KAPPA_RL = 12
    KAPPA_RR = 13
    AX_LT = 14
    AY_LT = 15
    DELTA = 16
    THROTTLE = 17
    BRAKE_MPA = 18
    ENERGY_J = 19  # battery energy drawn, net of regeneration [J]


N_STATES = len(State)


class Input(IntEnum):
    """Input indices."""

    THROTTLE = 0
    BRAKE_MPA = 1
    STEER = 2


class Env(IntEnum):
    """Environment indices."""

    MU = 0
    GRADE = 1
    BANK = 2
    WIND_X = 3
    WIND_Y = 4


class Out(IntEnum):
    """Indices of the intermediate quantities :func:`forces` writes (per wheel FL, FR, RL, RR)."""

    FX_FL = 0  # tyre longitudinal force, wheel frame [N] (4 entries)
    FY_FL = 4  # tyre lateral force, wheel frame [N] (4)
    FZ_FL = 8  # vertical load [N] (4)
    ALPHA_FL = 12  # slip angle [rad] (4)
    T_DRIVE_FL = 16  # drive torque on the wheel [N m] (4)
    T_BRAKE_FL = 20  # brake torque opposing spin [N m] (4)
    FX_BODY = 24  # total body-frame force and yaw moment, all sources [N], [N m]
    FY_BODY = 25
    MZ_BODY = 26
    AX_SPEC = 27  # specific force / m (what an accelerometer reads) [m/s^2]
    AY_SPEC = 28
    MOTOR_TORQUE = 29  # [N m]
    MOTOR_SPEED = 30  # [rad/s]
    FX_AERO = 31
    FY_AERO = 32
    BATTERY_POWER = 33  # [W], negative when regenerating


N_OUT = 34


class KernelParams(NamedTuple):
    """The car as the compiled kernels read it: floats, by name. Most are a :class:`VehicleParams`
    field under the same name or the one ``RENAMED`` gives; the rest are derived in
    :func:`kernel_params`."""

    mass_kg: float
    yaw_inertia_kgm2: float
    lf: float
    lr: float
    cg_height_m: float
    track_front_m: float
    track_rear_m: float
    roll_front_share: float
    load_transfer_tau: float
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kgm3: float
    side_force_coefficient: float
    side_area_m2: float
    center_of_pressure_ahead_of_cg_m: float
    rolling_resistance: float
    wheel_radius: float
    wheel_inertia: float
    wheel_damping: float
    tire_nominal_load_n: float
    tire_long_b: float
    tire_long_c: float
    tire_long_d: float
    tire_long_e: float
    tire_lat_c: float
    tire_lat_d: float
    tire_lat_e: float
    tire_lat_stiffness_load_curvature: float
    tire_lat_friction_load_sensitivity: float
    relaxation_length: float
    low_speed: float
    motor_max_torque: float
    motor_max_power: float
    motor_max_speed: float
    gear_ratio: float
    motor_efficiency: float
    battery_voltage: float
    regen_max_power: float
    charge_current_max: float
    regen_fade_speed: float
    throttle_tau: float
    brake_max_mpa: float
    brake_tau: float
    abs_slip_start: float
    abs_slip_full: float
    brake_hold_speed: float
    steer_max: float
    steer_rate_max: float
    steer_tau: float
    tire_long_peak_x: float
    tire_lat_peak_x: float
    tire_lat_k1_fz0: float
    drive_front: float
    drive_rear: float
    brake_nm_per_mpa_front: float
    brake_nm_per_mpa_rear: float
    brake_nm_per_mpa_car: float
    regen_on: float
    abs_on: float
    tcs_on: float


RENAMED = {
    "lf": "cg_to_front_axle_m",
    "lr": "cg_to_rear_axle_m",
    "roll_front_share": "roll_stiffness_front_share",
    "load_transfer_tau": "load_transfer_time_constant_s",
    "rolling_resistance": "rolling_resistance_coefficient",
    "wheel_radius": "wheel_radius_m",
    "wheel_inertia": "wheel_inertia_kgm2",
    "wheel_damping": "wheel_damping_nms",
    "relaxation_length": "tire_long_relaxation_length_m",
    "low_speed": "tire_low_speed_m_s",
    "motor_max_torque": "motor_max_torque_nm",
    "motor_max_power": "motor_max_power_w",
    "motor_max_speed": "motor_max_speed_rad_s",
    "battery_voltage": "battery_voltage_v",
    "regen_max_power": "regen_max_power_w",
    "charge_current_max": "battery_max_charge_current_a",
    "regen_fade_speed": "regen_fade_speed_mps",
    "throttle_tau": "throttle_time_constant_s",
    "brake_max_mpa": "brake_max_pressure_mpa",
    "brake_tau": "brake_time_constant_s",
    "abs_slip_start": "brake_abs_slip_start",
    "abs_slip_full": "brake_abs_slip_full",
    "brake_hold_speed": "brake_hold_speed_rad_s",
    "steer_max": "steer_max_rad",
    "steer_rate_max": "steer_rate_max_rad_s",
    "steer_tau": "steer_time_constant_s",
}
"""Kernel names that differ from their :class:`VehicleParams` field's."""


def _tyre_derived(p: VehicleParams) -> dict[str, float]:
    """The Magic Formula peak arguments, and the lateral stiffness constant p_Ky1 F_z0, chosen so
    that B = tire_lat_b at the nominal load and mu = 1."""
    k_nominal = p.tire_lat_b * p.tire_lat_c * p.tire_lat_d * p.tire_nominal_load_n
    return {
        "tire_long_peak_x": peak_argument(p.tire_long_c, p.tire_long_e),
        "tire_lat_peak_x": peak_argument(p.tire_lat_c, p.tire_lat_e),
        "tire_lat_k1_fz0": k_nominal / math.sin(2.0 * math.atan(1.0 / p.tire_lat_stiffness_load_curvature)),
    }


def _drive_and_brakes(p: VehicleParams) -> dict[str, float]:
    """Per-wheel drive shares (summing to 1), per-wheel brake torque per MPa, and the switches."""
    # Eq. 6 gives one wheel's torque at pressure P; the split sends 2 x share of it to each front
    # wheel and 2 x (1 - share) to each rear one, so the four add up to 4 x eq. 6.
    t_per_mpa = brake_torque_per_pa(p.brake_friction_coefficient, p.brake_bore_m, p.brake_pad_mean_radius_m) * MPA_TO_PA
    return {
        "drive_front": {"front": 0.5, "rear": 0.0, "all": 0.25}[p.driven_axle],
        "drive_rear": {"front": 0.0, "rear": 0.5, "all": 0.25}[p.driven_axle],
        "brake_nm_per_mpa_front": 2.0 * p.brake_front_share * t_per_mpa,
        "brake_nm_per_mpa_rear": 2.0 * (1.0 - p.brake_front_share) * t_per_mpa,
        "brake_nm_per_mpa_car": 4.0 * t_per_mpa,
        "regen_on": 1.0 if p.regen_braking else 0.0,
        "abs_on": 1.0 if p.brake_abs else 0.0,
        "tcs_on": 1.0 if p.traction_control else 0.0,
    }


DERIVED = (
    "tire_long_peak_x",
    "tire_lat_peak_x",
    "tire_lat_k1_fz0",
    "drive_front",
    "drive_rear",
    "brake_nm_per_mpa_front",
    "brake_nm_per_mpa_rear",
    "brake_nm_per_mpa_car",
    "regen_on",
    "abs_on",
    "tcs_on",
)
"""What :func:`_tyre_derived` and :func:`_drive_and_brakes` compute."""


def kernel_params(p: VehicleParams) -> KernelParams:
    """Flatten :class:`VehicleParams` into the float tuple the compiled kernels read; the
    quantities derived from several fields are computed here, once."""
    direct = {name: float(getattr(p, RENAMED.get(name, name))) for name in KernelParams._fields if name not in DERIVED}
    return KernelParams(**direct, **_tyre_derived(p), **_drive_and_brakes(p))


@njit(cache=True)
def soft_abs(v: float, v0: float) -> float:
    """``|v|`` above ``v0``; below it the C1 blend ``(v0 + v^2 / v0) / 2`` (never below v0 / 2)."""
    a = abs(v)
    return a if a >= v0 else 0.5 * (v0 + a * a / v0)


@njit(cache=True)
def wheel_position(i, params):  # type: ignore[no-untyped-def]
    """Wheel ``i``'s (0-3: FL, FR, RL, RR) position from the CG in body axes [m], and if it is a front one."""
    front = i < 2
    half_track = 0.5 * (params.track_front_m if front else params.track_rear_m)
    return (params.lf if front else -params.lr), (half_track if i % 2 == 0 else -half_track), front


@njit(cache=True)
def wheel_loads(x, weight, params):  # type: ignore[no-untyped-def]
    """The four vertical loads [N]: static, plus the quasi-static transfer of the lagged specific
    accelerations (pitch by the CG height, roll split by the roll-stiffness share)."""
    m, wheelbase = params.mass_kg, params.lf + params.lr
    ax_lt, ay_lt = x[State.AX_LT], x[State.AY_LT]
    fz_front = weight * params.lr / wheelbase - m * ax_lt * params.cg_height_m / wheelbase
    fz_rear = weight * params.lf / wheelbase + m * ax_lt * params.cg_height_m / wheelbase
    dfz_front = m * ay_lt * params.cg_height_m * params.roll_front_share / params.track_front_m
    dfz_rear = m * ay_lt * params.cg_height_m * (1.0 - params.roll_front_share) / params.track_rear_m
    return (
        max(0.5 * fz_front - dfz_front, 0.0),
        max(0.5 * fz_front + dfz_front, 0.0),
        max(0.5 * fz_rear - dfz_rear, 0.0),
        max(0.5 * fz_rear + dfz_rear, 0.0),
    )


@njit(cache=True)
def motor_and_brakes(x, vx, mu, params):  # type: ignore[no-untyped-def]
    """Motor torque [N m] and speed [rad/s] (eq. 2-3: the driven wheels' mean speed, the open
    differential's split), and the brake pressure [MPa] with the friction brakes' share of it (the
    motor takes what it can of the demand; ABS on a driven wheel cuts that). Traction control
    fades the drive as ABS the brake, on the driven wheel of most drive slip."""
    omega_driven = params.drive_front * (x[State.OMEGA_FL] + x[State.OMEGA_FR]) + params.drive_rear * (
        x[State.OMEGA_RL] + x[State.OMEGA_RR]
    )
    omega_m = params.gear_ratio * omega_driven
    brake_mpa = max(x[State.BRAKE_MPA], 0.0)
    abs_driven = 1.0
    tcs = 1.0
    for i in range(4):
        if (params.drive_front if i < 2 else params.drive_rear) > 0.0:
            kappa = x[State.KAPPA_FL + i]
            if params.abs_on > 0.0:
                abs_driven = min(abs_driven, abs_factor(kappa, mu, params.abs_slip_start, params.abs_slip_full))
            if params.tcs_on > 0.0:
                tcs = min(tcs, abs_factor(-kappa, mu, params.abs_slip_start, params.abs_slip_full))
    t_regen, friction_share = brake_blend(brake_mpa, omega_m, vx, abs_driven, params)
    t_limit = motor_torque_limit(omega_m, params.motor_max_torque, params.motor_max_power, params.motor_max_speed)
    return x[State.THROTTLE] * t_limit * tcs - t_regen, omega_m, brake_mpa, friction_share


@njit(cache=True)
def forces(x, u, env, params, out):  # type: ignore[no-untyped-def]
    """Tyre, drive, brake, aerodynamic and gravity forces at state ``x``; written into ``out`` (:class:`Out`)."""
    vx, vy, r, psi = x[State.VX], x[State.VY], x[State.R], x[State.PSI]
    delta = x[State.DELTA]
    mu, grade, bank = env[Env.MU], env[Env.GRADE], env[Env.BANK]
    m, g = params.mass_kg, GRAVITY_MPS2
    weight = m * g * math.cos(grade) * math.cos(bank)
    loads = wheel_loads(x, weight, params)
    t_motor, omega_m, brake_mpa, friction_share = motor_and_brakes(x, vx, mu, params)
    t_axle = params.gear_ratio * t_motor

    fx_body = 0.0
    fy_body = 0.0
    mz = 0.0
    for i in range(4):
        xi, yi, front = wheel_position(i, params)
        d_i = delta if front else 0.0
        fz = loads[i]
        # Wheel-centre velocity in wheel axes.
        vxw = vx - r * yi
        vyw = vy + r * xi
        cd, sd = math.cos(d_i), math.sin(d_i)
        v_long = vxw * cd + vyw * sd
        v_lat = -vxw * sd + vyw * cd
        alpha = -math.atan(v_lat / soft_abs(v_long, params.low_speed))
        kappa = x[State.KAPPA_FL + i]
        fx_t, fy_t = combined_forces(kappa, alpha, fz, mu, params)
        omega = x[State.OMEGA_FL + i]
        t_drive = t_axle * (params.drive_front if front else params.drive_rear)
        t_cmd = brake_mpa * friction_share * (params.brake_nm_per_mpa_front if front else params.brake_nm_per_mpa_rear)
        if params.abs_on > 0.0:
            t_cmd *= abs_factor(kappa, mu, params.abs_slip_start, params.abs_slip_full)
        t_brake = brake_torque_on_wheel(t_cmd, omega, params.brake_hold_speed, t_drive)
        # Tyre forces to body axes.
        fxb = fx_t * cd - fy_t * sd
        fyb = fx_t * sd + fy_t * cd
        fx_body += fxb
        fy_body += fyb
        mz += xi * fyb - yi * fxb
        out[Out.FX_FL + i] = fx_t
        out[Out.FY_FL + i] = fy_t
        out[Out.FZ_FL + i] = fz
        out[Out.ALPHA_FL + i] = alpha
        out[Out.T_DRIVE_FL + i] = t_drive
        out[Out.T_BRAKE_FL + i] = t_brake

    fxa, fya, mza = aero_forces(vx, vy, psi, env[Env.WIND_X], env[Env.WIND_Y], params)
    f_roll = rolling_resistance_n(vx, weight, params)
    fx_spec = fx_body + fxa - f_roll  # forces an accelerometer feels (no gravity)
    fy_spec = fy_body + fya
    out[Out.FX_BODY] = fx_spec - m * g * math.sin(grade)
    out[Out.FY_BODY] = fy_spec + m * g * math.sin(bank)
    out[Out.MZ_BODY] = mz + mza
    out[Out.AX_SPEC] = fx_spec / m
    out[Out.AY_SPEC] = fy_spec / m
    out[Out.MOTOR_TORQUE] = t_motor
    out[Out.MOTOR_SPEED] = omega_m
    out[Out.FX_AERO] = fxa
    out[Out.FY_AERO] = fya
    out[Out.BATTERY_POWER] = battery_power(t_motor, omega_m, params.motor_efficiency)


@njit(cache=True)
def derivatives(x, u, env, params, out, dx):  # type: ignore[no-untyped-def]
    """``dx = f(x, u, env, p)``; ``out`` receives the intermediate forces (see :func:`forces`)."""
    forces(x, u, env, params, out)
    vx, vy, r, psi = x[State.VX], x[State.VY], x[State.R], x[State.PSI]
    m = params.mass_kg
    c, s = math.cos(psi), math.sin(psi)
    dx[State.X] = vx * c - vy * s
    dx[State.Y] = vx * s + vy * c
    dx[State.PSI] = r
    dx[State.VX] = out[Out.FX_BODY] / m + r * vy
    dx[State.VY] = out[Out.FY_BODY] / m - r * vx
    dx[State.R] = out[Out.MZ_BODY] / params.yaw_inertia_kgm2
    delta = x[State.DELTA]
    for i in range(4):
        xi, yi, front = wheel_position(i, params)
        d_i = delta if front else 0.0
        v_long = (vx - r * yi) * math.cos(d_i) + (vy + r * xi) * math.sin(d_i)
        omega = x[State.OMEGA_FL + i]
        # Eq. 4: I_w domega/dt = T_drive - T_brake - B_d omega - R F_x.
        dx[State.OMEGA_FL + i] = (
            out[Out.T_DRIVE_FL + i]
            - out[Out.T_BRAKE_FL + i]
            - params.wheel_damping * omega
            - params.wheel_radius * out[Out.FX_FL + i]
        ) / params.wheel_inertia
        # Transient slip: sigma dkappa/dt + |v| kappa = omega R - v.
        dx[State.KAPPA_FL + i] = (
            omega * params.wheel_radius - v_long - soft_abs(v_long, params.low_speed) * x[State.KAPPA_FL + i]
        ) / params.relaxation_length
    dx[State.ENERGY_J] = out[Out.BATTERY_POWER]
    dx[State.AX_LT] = (out[Out.AX_SPEC] - x[State.AX_LT]) / params.load_transfer_tau
    dx[State.AY_LT] = (out[Out.AY_SPEC] - x[State.AY_LT]) / params.load_transfer_tau
    # Actuators: first-order lags, the steering one also rate limited.
    thr_cmd = min(max(u[Input.THROTTLE], 0.0), 1.0)
    brk_cmd = min(max(u[Input.BRAKE_MPA], 0.0), params.brake_max_mpa)
    steer_cmd = min(max(u[Input.STEER], -params.steer_max), params.steer_max)
    dx[State.THROTTLE] = (thr_cmd - x[State.THROTTLE]) / params.throttle_tau
    dx[State.BRAKE_MPA] = (brk_cmd - x[State.BRAKE_MPA]) / params.brake_tau
    rate = (steer_cmd - delta) / params.steer_tau
    dx[State.DELTA] = min(max(rate, -params.steer_rate_max), params.steer_rate_max)


@njit(cache=True)
def integrate(x, u, env, params, dt, n_steps):  # type: ignore[no-untyped-def]
    """Advance ``x`` in place by ``n_steps`` classic RK4 steps of ``dt`` with ``u``, ``env`` held.

    Returns the number of steps completed: fewer than ``n_steps`` when the state became non-finite,
    in which case ``x`` holds the last finite state.
    """
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    out = np.empty(N_OUT)
    for step in range(n_steps):
        derivatives(x, u, env, params, out, k1)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        derivatives(xt, u, env, params, out, k2)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        derivatives(xt, u, env, params, out, k3)
        for j in range(n):
            xt[j] = x[j] + dt * k3[j]
        derivatives(xt, u, env, params, out, k4)
        ok = True
        for j in range(n):
            xt[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not math.isfinite(xt[j]):
                ok = False
        if not ok:
            return step
        for j in range(n):
            x[j] = xt[j]
    return n_steps


@njit(cache=True)
def evaluate(x, u, env, params):  # type: ignore[no-untyped-def]
    """The derivative and the intermediate forces at one state (for measurements and tests)."""
    out = np.empty(N_OUT)
    dx = np.empty(x.shape[0])
    derivatives(x, u, env, params, out, dx)
    return dx, out
