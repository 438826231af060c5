"""Planar two-track vehicle dynamics: the pure function ``f(x, u, env, p) -> x_dot`` and RK4.

State (:class:`S`): ground position X, Y and yaw psi; body velocities v_x, v_y and yaw rate r; the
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
Environment ``env`` (:class:`E`): road mu, grade [rad] (positive uphill), bank [rad] (positive when
the road slopes down to the car's left), the air's ground velocity [m/s].
"""

from __future__ import annotations

import math
from collections import namedtuple
from enum import IntEnum

import numpy as np
from numba import njit

from avctl.vehicle.aero import aero_forces
from avctl.vehicle.brakes import MPA_TO_PA, abs_factor, brake_torque_on_wheel, brake_torque_per_pa
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.powertrain import battery_power, brake_blend, motor_torque_limit
from avctl.vehicle.tire import combined_forces, peak_argument


class S(IntEnum):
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


N_STATES = len(S)


class U(IntEnum):
    """Input indices."""

    THROTTLE = 0
    BRAKE_MPA = 1
    STEER = 2


class E(IntEnum):
    """Environment indices."""

    MU = 0
    GRADE = 1
    BANK = 2
    WIND_X = 3
    WIND_Y = 4


class O(IntEnum):  # noqa: E742 - O for outputs, used as O.FX_FL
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

RR_SMOOTH_SPEED_MPS = 0.05
"""Rolling resistance is scaled by tanh(v / this) so it vanishes at rest [m/s]."""

KernelParams = namedtuple(  # type: ignore[misc]
    "KernelParams",
    [
        "mass_kg",
        "yaw_inertia_kgm2",
        "lf",
        "lr",
        "cg_height_m",
        "track_front_m",
        "track_rear_m",
        "roll_front_share",
        "load_transfer_tau",
        "drag_coefficient",
        "frontal_area_m2",
        "air_density_kgm3",
        "side_force_coefficient",
        "side_area_m2",
        "center_of_pressure_ahead_of_cg_m",
        "rolling_resistance",
        "wheel_radius",
        "wheel_inertia",
        "wheel_damping",
        "tire_nominal_load_n",
        "tire_long_b",
        "tire_long_c",
        "tire_long_d",
        "tire_long_e",
        "tire_long_peak_x",
        "tire_lat_c",
        "tire_lat_d",
        "tire_lat_e",
        "tire_lat_peak_x",
        "tire_lat_k1_fz0",
        "tire_lat_stiffness_load_curvature",
        "tire_lat_friction_load_sensitivity",
        "relaxation_length",
        "low_speed",
        "motor_max_torque",
        "motor_max_power",
        "motor_max_speed",
        "gear_ratio",
        "motor_efficiency",
        "battery_voltage",
        "regen_on",
        "regen_max_power",
        "charge_current_max",
        "regen_fade_speed",
        "drive_front",
        "drive_rear",
        "throttle_tau",
        "brake_nm_per_mpa_front",
        "brake_nm_per_mpa_rear",
        "brake_nm_per_mpa_car",
        "brake_max_mpa",
        "brake_tau",
        "abs_on",
        "abs_slip_start",
        "abs_slip_full",
        "brake_hold_speed",
        "steer_max",
        "steer_rate_max",
        "steer_tau",
    ],
)


def kernel_params(p: VehicleParams) -> KernelParams:
    """Flatten :class:`VehicleParams` into the float tuple the compiled kernels read.

    Derived here, once: the Magic Formula peak arguments, the lateral stiffness constant p_Ky1 F_z0
    (chosen so that B = tire_lat_b at the nominal load and mu = 1), per-wheel drive shares and the
    per-wheel brake torque per MPa (eq. 6 with the front/rear split).
    """
    lat_peak = peak_argument(p.tire_lat_c, p.tire_lat_e)
    fz0 = p.tire_nominal_load_n
    k_nominal = p.tire_lat_b * p.tire_lat_c * p.tire_lat_d * fz0
    k1_fz0 = k_nominal / math.sin(2.0 * math.atan(1.0 / p.tire_lat_stiffness_load_curvature))
    drive_front = {"front": 0.5, "rear": 0.0, "all": 0.25}[p.driven_axle]
    drive_rear = {"front": 0.0, "rear": 0.5, "all": 0.25}[p.driven_axle]
    # Eq. 6 gives one wheel's torque at pressure P; the split sends 2 x share of it to each front
    # wheel and 2 x (1 - share) to each rear one, so the four add up to 4 x eq. 6.
    t_per_mpa = brake_torque_per_pa(p.brake_friction_coefficient, p.brake_bore_m, p.brake_pad_mean_radius_m) * MPA_TO_PA
    return KernelParams(
        mass_kg=p.mass_kg,
        yaw_inertia_kgm2=p.yaw_inertia_kgm2,
        lf=p.cg_to_front_axle_m,
        lr=p.cg_to_rear_axle_m,
        cg_height_m=p.cg_height_m,
        track_front_m=p.track_front_m,
        track_rear_m=p.track_rear_m,
        roll_front_share=p.roll_stiffness_front_share,
        load_transfer_tau=p.load_transfer_time_constant_s,
        drag_coefficient=p.drag_coefficient,
        frontal_area_m2=p.frontal_area_m2,
        air_density_kgm3=p.air_density_kgm3,
        side_force_coefficient=p.side_force_coefficient,
        side_area_m2=p.side_area_m2,
        center_of_pressure_ahead_of_cg_m=p.center_of_pressure_ahead_of_cg_m,
        rolling_resistance=p.rolling_resistance_coefficient,
        wheel_radius=p.wheel_radius_m,
        wheel_inertia=p.wheel_inertia_kgm2,
        wheel_damping=p.wheel_damping_nms,
        tire_nominal_load_n=fz0,
        tire_long_b=p.tire_long_b,
        tire_long_c=p.tire_long_c,
        tire_long_d=p.tire_long_d,
        tire_long_e=p.tire_long_e,
        tire_long_peak_x=peak_argument(p.tire_long_c, p.tire_long_e),
        tire_lat_c=p.tire_lat_c,
        tire_lat_d=p.tire_lat_d,
        tire_lat_e=p.tire_lat_e,
        tire_lat_peak_x=lat_peak,
        tire_lat_k1_fz0=k1_fz0,
        tire_lat_stiffness_load_curvature=p.tire_lat_stiffness_load_curvature,
        tire_lat_friction_load_sensitivity=p.tire_lat_friction_load_sensitivity,
        relaxation_length=p.tire_long_relaxation_length_m,
        low_speed=p.tire_low_speed_m_s,
        motor_max_torque=p.motor_max_torque_nm,
        motor_max_power=p.motor_max_power_w,
        motor_max_speed=p.motor_max_speed_rad_s,
        gear_ratio=p.gear_ratio,
        motor_efficiency=p.motor_efficiency,
        battery_voltage=p.battery_voltage_v,
        regen_on=1.0 if p.regen_braking else 0.0,
        regen_max_power=p.regen_max_power_w,
        charge_current_max=p.battery_max_charge_current_a,
        regen_fade_speed=p.regen_fade_speed_mps,
        drive_front=drive_front,
        drive_rear=drive_rear,
        throttle_tau=p.throttle_time_constant_s,
        brake_nm_per_mpa_front=2.0 * p.brake_front_share * t_per_mpa,
        brake_nm_per_mpa_rear=2.0 * (1.0 - p.brake_front_share) * t_per_mpa,
        brake_nm_per_mpa_car=4.0 * t_per_mpa,
        brake_max_mpa=p.brake_max_pressure_mpa,
        brake_tau=p.brake_time_constant_s,
        abs_on=1.0 if p.brake_abs else 0.0,
        abs_slip_start=p.brake_abs_slip_start,
        abs_slip_full=p.brake_abs_slip_full,
        brake_hold_speed=p.brake_hold_speed_rad_s,
        steer_max=p.steer_max_rad,
        steer_rate_max=p.steer_rate_max_rad_s,
        steer_tau=p.steer_time_constant_s,
    )


@njit(cache=True)
def soft_abs(v: float, v0: float) -> float:
    """``|v|`` above ``v0``; below it the C1 blend ``(v0 + v^2 / v0) / 2`` (never below v0 / 2)."""
    a = abs(v)
    return a if a >= v0 else 0.5 * (v0 + a * a / v0)


@njit(cache=True)
def forces(x, u, env, kp, out):  # type: ignore[no-untyped-def]
    """Tyre, drive, brake, aerodynamic and gravity forces at state ``x``; written into ``out`` (O)."""
    vx, vy, r, psi = x[S.VX], x[S.VY], x[S.R], x[S.PSI]
    delta = x[S.DELTA]
    mu, grade, bank = env[E.MU], env[E.GRADE], env[E.BANK]
    m, g = kp.mass_kg, GRAVITY_MPS2
    wheelbase = kp.lf + kp.lr

    # Quasi-static load transfer from the lagged specific accelerations.
    weight = m * g * math.cos(grade) * math.cos(bank)
    ax_lt, ay_lt = x[S.AX_LT], x[S.AY_LT]
    fz_front = weight * kp.lr / wheelbase - m * ax_lt * kp.cg_height_m / wheelbase
    fz_rear = weight * kp.lf / wheelbase + m * ax_lt * kp.cg_height_m / wheelbase
    dfz_front = m * ay_lt * kp.cg_height_m * kp.roll_front_share / kp.track_front_m
    dfz_rear = m * ay_lt * kp.cg_height_m * (1.0 - kp.roll_front_share) / kp.track_rear_m

    # Motor (eq. 2-3): speed from the driven wheels' mean, torque split by the open differential.
    # drive shares are per wheel and sum to 1, so this is the driven wheels' mean speed.
    omega_driven = kp.drive_front * (x[S.OMEGA_FL] + x[S.OMEGA_FR]) + kp.drive_rear * (x[S.OMEGA_RL] + x[S.OMEGA_RR])
    omega_m = kp.gear_ratio * omega_driven
    brake_mpa = max(x[S.BRAKE_MPA], 0.0)
    # Blended brakes: the motor takes what it can of the demand; ABS on a driven wheel cuts it.
    abs_driven = 1.0
    if kp.abs_on > 0.0:
        for i in range(4):
            if (kp.drive_front if i < 2 else kp.drive_rear) > 0.0:
                abs_driven = min(abs_driven, abs_factor(x[S.KAPPA_FL + i], kp.abs_slip_start, kp.abs_slip_full))
    t_regen, friction_share = brake_blend(brake_mpa, omega_m, vx, abs_driven, kp)
    t_motor = (
        x[S.THROTTLE] * motor_torque_limit(omega_m, kp.motor_max_torque, kp.motor_max_power, kp.motor_max_speed)
        - t_regen
    )
    t_axle = kp.gear_ratio * t_motor

    fx_body = 0.0
    fy_body = 0.0
    mz = 0.0
    for i in range(4):
        front = i < 2
        left = i % 2 == 0
        xi = kp.lf if front else -kp.lr
        half_track = 0.5 * (kp.track_front_m if front else kp.track_rear_m)
        yi = half_track if left else -half_track
        d_i = delta if front else 0.0
        fz = (0.5 * fz_front if front else 0.5 * fz_rear) + (
            -(dfz_front if front else dfz_rear) if left else (dfz_front if front else dfz_rear)
        )
        fz = max(fz, 0.0)
        # Wheel-centre velocity in wheel axes.
        vxw = vx - r * yi
        vyw = vy + r * xi
        cd, sd = math.cos(d_i), math.sin(d_i)
        v_long = vxw * cd + vyw * sd
        v_lat = -vxw * sd + vyw * cd
        alpha = -math.atan(v_lat / soft_abs(v_long, kp.low_speed))
        kappa = x[S.KAPPA_FL + i]
        fx_t, fy_t = combined_forces(kappa, alpha, fz, mu, kp)
        omega = x[S.OMEGA_FL + i]
        t_drive = t_axle * (kp.drive_front if front else kp.drive_rear)
        t_cmd = brake_mpa * friction_share * (kp.brake_nm_per_mpa_front if front else kp.brake_nm_per_mpa_rear)
        if kp.abs_on > 0.0:
            t_cmd *= abs_factor(kappa, kp.abs_slip_start, kp.abs_slip_full)
        t_brake = brake_torque_on_wheel(t_cmd, omega, kp.brake_hold_speed)
        # Tyre forces to body axes.
        fxb = fx_t * cd - fy_t * sd
        fyb = fx_t * sd + fy_t * cd
        fx_body += fxb
        fy_body += fyb
        mz += xi * fyb - yi * fxb
        out[O.FX_FL + i] = fx_t
        out[O.FY_FL + i] = fy_t
        out[O.FZ_FL + i] = fz
        out[O.ALPHA_FL + i] = alpha
        out[O.T_DRIVE_FL + i] = t_drive
        out[O.T_BRAKE_FL + i] = t_brake

    fxa, fya, mza = aero_forces(vx, vy, psi, env[E.WIND_X], env[E.WIND_Y], kp)
    f_roll = kp.rolling_resistance * weight * math.tanh(vx / RR_SMOOTH_SPEED_MPS)
    fx_spec = fx_body + fxa - f_roll  # forces an accelerometer feels (no gravity)
    fy_spec = fy_body + fya
    out[O.FX_BODY] = fx_spec - m * g * math.sin(grade)
    out[O.FY_BODY] = fy_spec + m * g * math.sin(bank)
    out[O.MZ_BODY] = mz + mza
    out[O.AX_SPEC] = fx_spec / m
    out[O.AY_SPEC] = fy_spec / m
    out[O.MOTOR_TORQUE] = t_motor
    out[O.MOTOR_SPEED] = omega_m
    out[O.FX_AERO] = fxa
    out[O.FY_AERO] = fya
    out[O.BATTERY_POWER] = battery_power(t_motor, omega_m, kp.motor_efficiency)


@njit(cache=True)
def derivatives(x, u, env, kp, out, dx):  # type: ignore[no-untyped-def]
    """``dx = f(x, u, env, p)``; ``out`` receives the intermediate forces (see :func:`forces`)."""
    forces(x, u, env, kp, out)
    vx, vy, r, psi = x[S.VX], x[S.VY], x[S.R], x[S.PSI]
    m = kp.mass_kg
    c, s = math.cos(psi), math.sin(psi)
    dx[S.X] = vx * c - vy * s
    dx[S.Y] = vx * s + vy * c
    dx[S.PSI] = r
    dx[S.VX] = out[O.FX_BODY] / m + r * vy
    dx[S.VY] = out[O.FY_BODY] / m - r * vx
    dx[S.R] = out[O.MZ_BODY] / kp.yaw_inertia_kgm2
    delta = x[S.DELTA]
    for i in range(4):
        front = i < 2
        xi = kp.lf if front else -kp.lr
        half_track = 0.5 * (kp.track_front_m if front else kp.track_rear_m)
        yi = half_track if i % 2 == 0 else -half_track
        d_i = delta if front else 0.0
        v_long = (vx - r * yi) * math.cos(d_i) + (vy + r * xi) * math.sin(d_i)
        omega = x[S.OMEGA_FL + i]
        # Eq. 4: I_w domega/dt = T_drive - T_brake - B_d omega - R F_x.
        dx[S.OMEGA_FL + i] = (
            out[O.T_DRIVE_FL + i]
            - out[O.T_BRAKE_FL + i]
            - kp.wheel_damping * omega
            - kp.wheel_radius * out[O.FX_FL + i]
        ) / kp.wheel_inertia
        # Transient slip: sigma dkappa/dt + |v| kappa = omega R - v.
        dx[S.KAPPA_FL + i] = (
            omega * kp.wheel_radius - v_long - soft_abs(v_long, kp.low_speed) * x[S.KAPPA_FL + i]
        ) / kp.relaxation_length
    dx[S.ENERGY_J] = out[O.BATTERY_POWER]
    dx[S.AX_LT] = (out[O.AX_SPEC] - x[S.AX_LT]) / kp.load_transfer_tau
    dx[S.AY_LT] = (out[O.AY_SPEC] - x[S.AY_LT]) / kp.load_transfer_tau
    # Actuators: first-order lags, the steering one also rate limited.
    thr_cmd = min(max(u[U.THROTTLE], 0.0), 1.0)
    brk_cmd = min(max(u[U.BRAKE_MPA], 0.0), kp.brake_max_mpa)
    steer_cmd = min(max(u[U.STEER], -kp.steer_max), kp.steer_max)
    dx[S.THROTTLE] = (thr_cmd - x[S.THROTTLE]) / kp.throttle_tau
    dx[S.BRAKE_MPA] = (brk_cmd - x[S.BRAKE_MPA]) / kp.brake_tau
    rate = (steer_cmd - delta) / kp.steer_tau
    dx[S.DELTA] = min(max(rate, -kp.steer_rate_max), kp.steer_rate_max)


@njit(cache=True)
def integrate(x, u, env, kp, dt, n_steps):  # type: ignore[no-untyped-def]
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
        derivatives(x, u, env, kp, out, k1)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        derivatives(xt, u, env, kp, out, k2)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        derivatives(xt, u, env, kp, out, k3)
        for j in range(n):
            xt[j] = x[j] + dt * k3[j]
        derivatives(xt, u, env, kp, out, k4)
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
def evaluate(x, u, env, kp):  # type: ignore[no-untyped-def]
    """The derivative and the intermediate forces at one state (for measurements and tests)."""
    out = np.empty(N_OUT)
    dx = np.empty(x.shape[0])
    derivatives(x, u, env, kp, out, dx)
    return dx, out
