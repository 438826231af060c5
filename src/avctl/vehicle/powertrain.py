"""Electric motor, single-gear transmission (eq. 2-3), battery and blended regenerative braking.

The motor delivers ``throttle x T_max(omega_m)``: a torque limit below base speed, constant power
above it (500 N m to 200 rad/s, then 100 kW to 600 rad/s [code]), nothing beyond the top speed.
The motor turns at ``k_g`` times the mean speed of the driven wheels (open differential) and its
torque, times ``k_g``, is split equally between them. We write the gear relation physically
(``omega_motor = k_g omega_wheel``); the paper's eq. 3 writes it the other way round.

Regenerative braking is ours (the paper's car has friction brakes only): the brake pedal asks for a
wheel torque, the motor delivers what it can of it as generator (its torque map, its generating
power limit, the battery's charge-current limit, fading out at walking pace, cut back by ABS on the
driven wheels), and the friction brakes add the rest with their usual front/rear split. Every plant
and the tuning model call :func:`brake_blend`, so they brake alike.
"""

from __future__ import annotations

from numba import njit

TOP_SPEED_FADE = 0.02
"""Fraction of the motor's top speed over which its torque fades to zero (keeps f smooth) [-]."""


@njit(cache=True)
def motor_torque_limit(omega_m: float, t_max: float, p_max: float, omega_max: float) -> float:
    """Available motor torque [N m] at motor speed ``omega_m`` [rad/s] (either direction)."""
    w = abs(omega_m)
    t = t_max if w * t_max <= p_max else p_max / w
    fade_start = omega_max * (1.0 - TOP_SPEED_FADE)
    if w > fade_start:
        t *= max(0.0, (omega_max - w) / (omega_max - fade_start))
    return t


@njit(cache=True)
def battery_power(t_e: float, omega_m: float, eta: float) -> float:
    """Battery power [W], eq. 2's current ``I_b = T_e omega / (u_b eta^k)`` times u_b; k = 1
    motoring, -1 generating (negative: the battery is charged)."""
    p = t_e * omega_m
    return p / eta if p >= 0.0 else p * eta


@njit(cache=True)
def regen_torque_limit(omega_m: float, v: float, params) -> float:  # type: ignore[no-untyped-def]
    """The largest generating torque the motor may apply [N m, >= 0] at motor speed ``omega_m``
    [rad/s] and car speed ``v`` [m/s]: its torque map, capped by the generating power and by the
    battery's charge current (``|T omega| eta <= I_max u_b``), fading to 0 below the fade speed."""
    w = abs(omega_m)
    if params.regen_on == 0.0 or w < 1e-6 or v <= 0.0:
        return 0.0
    t = motor_torque_limit(w, params.motor_max_torque, params.motor_max_power, params.motor_max_speed)
    t = min(
        t,
        params.regen_max_power / w,
        params.charge_current_max * params.battery_voltage / (w * params.motor_efficiency),
    )
    return t * min(1.0, v / params.regen_fade_speed)


@njit(cache=True)
def brake_blend(brake_mpa: float, omega_m: float, v: float, abs_share: float, params) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Split a brake pressure demand between the motor and the friction brakes.

    Returns ``(generating torque at the motor [N m, >= 0], share of the friction brakes' torque
    still applied [-])``. The demand is the wheel torque the pressure would give on all four
    wheels (eq. 6); ``abs_share`` in [0, 1] is what ABS lets through on the driven wheels, so that
    ABS keeps precedence over regeneration.
    """
    demand = brake_mpa * params.brake_nm_per_mpa_car
    if demand <= 0.0:
        return 0.0, 1.0
    regen_wheel = min(demand, params.gear_ratio * regen_torque_limit(omega_m, v, params) * abs_share)
    return regen_wheel / params.gear_ratio, (demand - regen_wheel) / demand


@njit(cache=True)
def rigid_wheel_forces(v, throttle, brake_mpa, grip_driven, grip_all, abs_share, params):  # type: ignore[no-untyped-def]
    """Ground forces of wheels rolling without slip (eq. 4 under its own assumption): the one
    longitudinal force model of the models with no wheel dynamics (the CommonRoad adapter, the
    tuning model). Returns ``(drive force [N], signed, negative when regenerating; friction brake
    force [N], >= 0, against forward motion; motor torque [N m])``; each capped by the grip of the
    wheels it acts on, the brakes regularised below the brake hold speed like the plant's."""
    r = params.wheel_radius
    omega_m = params.gear_ratio * v / r
    t_regen, friction_share = brake_blend(brake_mpa, omega_m, v, abs_share, params)
    t_motor = throttle * motor_torque_limit(
        omega_m, params.motor_max_torque, params.motor_max_power, params.motor_max_speed
    )
    t_motor -= t_regen
    f_drive = min(max(params.gear_ratio * t_motor / r, -grip_driven), grip_driven)
    hold = min(1.0, max(v, 0.0) / (params.brake_hold_speed * r))  # forward motion only
    # The friction brakes get what grip the regeneration leaves.
    grip_left = max(grip_all - max(-f_drive, 0.0), 0.0)
    f_brake = min(brake_mpa * friction_share * params.brake_nm_per_mpa_car / r, grip_left) * hold * abs_share
    return f_drive, f_brake, t_motor
