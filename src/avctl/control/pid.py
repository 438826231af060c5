"""The speed PID (eq. 16) and the pedal split: positive output -> throttle, negative -> brake.

Discrete parallel form at the controller's sample time ``Ts``::

    I_k = I_{k-1} + e_k Ts                       (held when clamping, see below)
    D_k = (tau D_{k-1} + (e_k - e_{k-1})) / (tau + Ts)   (derivative through a first-order filter)
    u_k = Kp e_k + Ki I_k + Kd D_k + k_ff a_ref,k

Anti-windup by clamping (conditional integration): the integrator does not integrate while the
output is saturated and the error would drive it further into saturation. The output range is
``[-brake_max_mpa, 1]``: above zero it is the throttle in [0, 1], below zero minus the brake pressure
in MPa ([code]'s convention; so a gain of 5 turns a 1 m/s overspeed into 5 MPa of braking).

Two modes (``pid.mode``):

* ``"paper"``: the paper's PID, its output straight to the pedals by its sign (:func:`pedal_split`).
  With gains tuned for speed error alone it chatters between throttle and brake.
* ``"production"`` (default): what production longitudinal controllers do (Autoware's PID
  longitudinal controller is the anchor). The PID's output is an acceleration correction [m/s^2]
  added to the planner's acceleration (feed-forward, read one pedal lag ahead) and limited in
  acceleration; the nominal car's longitudinal model turns it into a wheel force with drag, rolling
  resistance and the map's grade (slope compensation), and that force into a pedal:
  throttle through the motor map, brake pressure through eq. 6 (the car blends in regeneration).
  Between the two pedals lies a coasting band: from coasting, a pedal comes on only once the force
  asked for exceeds ``coast_band_mps2 x m`` either way, and it goes off when the force crosses
  zero (hysteresis), so drag and rolling resistance do the small decelerations. Each pedal command
  is then jerk limited: held close enough to the actuator's state (estimated with the nominal
  lags) that the wheel force it leads to changes no faster than ``mass x jerk_max`` (applying) or
  ``mass x brake_jerk_max`` (releasing the throttle, applying the brake), unless the demand is an
  emergency stop. Pressure above the largest deceleration's moves no force (ABS holds the tyres
  at their peak), so it is released at once and the jerk limit counts from below it. Since the
  brake's release is jerk limited, the PID's feedback brakes a car above its plan no harder than
  a release at that limit takes off before the speed meets the plan (:func:`approach_decel`, ours). One pedal
  at a time: a pedal is commanded only once the other's (jerk limited) command is back to zero
  (an emergency drops the throttle at once). At a standstill with a standing
  reference the brake holds the car.

Both modes are compiled pure functions (:func:`pid_update`, :func:`production_step`), used by the
closed loop through :class:`SpeedPID` and by the swarm tuner's batch simulation alike.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from avctl.settings.control import PIDSettings
from avctl.vehicle.dynamics import KernelParams, kernel_params
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams
from avctl.vehicle.powertrain import motor_torque_limit
from avctl.vehicle.road_load import drag_n, rolling_resistance_n

if TYPE_CHECKING:
    from avctl.control.interfaces import LongitudinalContext

# State vector layout: [integral, filtered derivative, previous error, started flag, and for the
# production law: pedal mode (1 drive, 0 coast, -1 brake), estimated throttle and brake states].
MODE, THROTTLE_EST, BRAKE_EST = 4, 5, 6
PID_STATE_SIZE = 7
DRIVE, COAST, BRAKE = 1.0, 0.0, -1.0
STANDING_MPS = 0.05
"""A reference below this speed asks the car to stand [m/s]."""
STOPPED_MPS = 0.3
"""Below this speed, with a standing reference, the brake holds the car [m/s]."""
ABS_GAP_MPS2 = 2.0
"""With the measured acceleration given: where the brake's pressure asks this much more
deceleration than the car shows [m/s^2], the tyres are at their limit (ABS), ..."""
APPROACH_FREE_DECEL_MPS2 = 2.0
"""The PID's feedback may always brake this much beyond the plan's own deceleration [m/s^2]
(:func:`approach_decel`): released at the jerk limit in under a second, it costs a short dip;
capped below it, the paper's general run tracks its speed 8 % worse (measured)."""
ROAD_DECEL_MARGIN_MPS2 = 0.5
"""... and pressure beyond that of the deceleration shown plus this [m/s^2] moves no force either
and is released at once: else, from the pressure of a dry road's 10 m/s^2, the release at the
jerk limit brakes a car on mu 0.5 at its limit for two more seconds (measured: the S-bend at mu
0.5, entered 3.4 m/s fast, brakes to a standstill and the joint MPC loses the car pulling away)."""


@njit(cache=True)
def pid_update(state, error, a_ref, kp, ki, kd, tau_d, k_ff, ts, u_min, u_max):  # type: ignore[no-untyped-def]
    """One PID step; updates ``state`` in place and returns the saturated output."""
    if state[3] == 0.0:  # first call: no derivative kick from an undefined previous error
        state[2] = error
        state[3] = 1.0
    d = (tau_d * state[1] + (error - state[2])) / (tau_d + ts)
    integral = state[0] + error * ts
    u = kp * error + ki * integral + kd * d + k_ff * a_ref
    u_sat = min(max(u, u_min), u_max)
    # Clamping: integrate only if not saturated, or if the error pulls the output back.
    if u == u_sat or (u > u_max and error < 0.0) or (u < u_min and error > 0.0):
        state[0] = integral
    else:
        u_sat = min(max(kp * error + ki * state[0] + kd * d + k_ff * a_ref, u_min), u_max)
    state[1] = d
    state[2] = error
    return u_sat


@njit(cache=True)
def lag_share(ts, tau):  # type: ignore[no-untyped-def]
    """The share of the gap to its input that a first-order lag of time constant ``tau`` [s]
    closes over ``ts`` [s] (exact for an input held over the step); 1 without a lag."""
    return 1.0 - math.exp(-ts / tau) if tau > 0.0 else 1.0


@njit(cache=True)
def pedal_split(u, brake_max_mpa):  # type: ignore[no-untyped-def]
    """(throttle [0, 1], brake [MPa]) from the PID output's sign."""
    if u >= 0.0:
        return min(u, 1.0), 0.0
    return 0.0, min(-u, brake_max_mpa)


@njit(cache=True)
def wheel_force_demand(a_cmd, v, grade, params):  # type: ignore[no-untyped-def]
    """The wheel force [N] that gives acceleration ``a_cmd`` [m/s^2] at speed ``v`` on ``grade``
    [rad] by the nominal car's eq. 1 (still air) and eq. 4 (the wheels' inertia)."""
    r = params.wheel_radius
    m_eff = params.mass_kg + 4.0 * params.wheel_inertia / (r * r)
    weight = params.mass_kg * GRAVITY_MPS2
    road_load = drag_n(v, params) + rolling_resistance_n(v, weight * math.cos(grade), params)
    return m_eff * a_cmd + road_load + weight * math.sin(grade)


def drive_accel_max(car: VehicleParams, speeds: np.ndarray) -> np.ndarray:
    """The largest acceleration the car's drive gives at each of ``speeds`` on a level road in
    still air [m/s^2]: the motor's torque limit through the gear (eq. 2-3), less drag and rolling
    resistance, over the mass with the wheels' inertia (eq. 1, 4; :func:`wheel_force_demand`)."""
    params = kernel_params(car)
    r = params.wheel_radius
    m_eff = params.mass_kg + 4.0 * params.wheel_inertia / (r * r)
    out = np.empty(len(speeds))
    for i, v in enumerate(speeds):
        omega = params.gear_ratio * max(float(v), 0.0) / r
        drive = params.gear_ratio * motor_torque_limit(omega, params.motor_max_torque, params.motor_max_power,
                                                       params.motor_max_speed) / r  # fmt: skip
        out[i] = (drive - wheel_force_demand(0.0, float(v), 0.0, params)) / m_eff
    return out


@njit(cache=True)
def approach_decel(overspeed, jerk):  # type: ignore[no-untyped-def]
    """The most the PID's feedback brakes beyond the plan's deceleration with the car
    ``overspeed`` [m/s] above the plan: ``sqrt(2 j e)`` [m/s^2], what a release at the jerk limit
    ``jerk`` takes off before the speed meets the plan (the speed lost in a release from ``d`` at
    ``j`` is ``d^2 / 2j``), or :data:`APPROACH_FREE_DECEL_MPS2` if that is more. Without it, a car
    4 m/s above its plan (ISO 3888-2 entered at 70 km/h) braked at the PID's saturation, an
    emergency stop, and the release from there at 3 m/s^3 took 3 s: it stood still 24 m on,
    where the plan asked for 11.7 m/s (the run's speed MSE 23 (m/s)^2; 0.93 with it)."""
    return max(math.sqrt(2.0 * jerk * overspeed), APPROACH_FREE_DECEL_MPS2)


@njit(cache=True)
def _jerk_limited(cmd, est, tau, force_per_unit, mass, j_up, j_down):  # type: ignore[no-untyped-def]
    """A pedal command held so close to the estimated actuator state ``est`` that the lagged
    actuator (first order, ``tau`` [s]) moves the wheel force no faster than ``mass x j``:
    ``|d force/dt| = force_per_unit |cmd - est| / tau``. Limiting the jerk the car will feel,
    rather than the command's own rate, leaves the lag's smoothing to count for it."""
    step_up = mass * j_up * tau / max(force_per_unit, 1.0)
    step_down = mass * j_down * tau / max(force_per_unit, 1.0)
    return min(max(cmd, est - step_down), est + step_up)


@njit(cache=True)
def production_step(state, error, v_ref, a_ref, v, grade, kp_, ki_, kd_, law, ts, car, a_meas):  # type: ignore[no-untyped-def]
    """One step of the production law; updates ``state`` and returns (throttle, brake MPa,
    acceleration demand m/s^2). ``law`` is :meth:`PIDSettings.law`, ``car`` the nominal car's
    :class:`~avctl.vehicle.dynamics.KernelParams`. The state carries the estimated throttle and
    brake actuator states (the nominal car's lags, driven by the commands sent). ``a_meas``, the
    measured acceleration [m/s^2] (NaN: not used, the PID's own law), bounds the deceleration the
    brake's pressure is taken to give (:data:`ROAD_DECEL_MARGIN_MPS2`). No default: numba's cache
    would not find a kernel whose omitted default is NaN (NaN is not equal to itself)."""
    tau_d, k_ff, a_max, d_max, j_up, j_down, emergency, band, hold, brake_max = law
    throttle, brake, u = 0.0, 0.0, 0.0
    r = car.wheel_radius
    omega_m = car.gear_ratio * max(v, 0.0) / r
    drive_max = car.gear_ratio * motor_torque_limit(omega_m, car.motor_max_torque, car.motor_max_power,
                                                    car.motor_max_speed) / r  # fmt: skip
    brake_per_mpa = car.brake_nm_per_mpa_car / r
    holding = v_ref < STANDING_MPS and v < STOPPED_MPS
    if holding:
        # Hold the car; start again from a clean integrator. The brake also outweighs the drive the
        # throttle, released but lagging, still gives (else a car that has just pulled away creeps
        # on under the holding pressure into whatever made it stop).
        state[0] = 0.0
        state[MODE] = BRAKE
        state[2] = error
        brake = min(hold + state[THROTTLE_EST] * drive_max / brake_per_mpa, brake_max)
    else:
        u = pid_update(state, error, a_ref, kp_, ki_, kd_, tau_d, k_ff, ts, -d_max, a_max)
        if error < 0.0 and v_ref >= STANDING_MPS:  # (a stop has nothing to undershoot)
            u = max(u, k_ff * a_ref - approach_decel(-error, j_up))
        force = wheel_force_demand(u, v, grade, car)
        threshold = band * car.mass_kg
        mode = state[MODE]
        if mode == DRIVE and force <= 0.0 or mode == BRAKE and force >= 0.0:
            mode = COAST
        if mode == COAST:
            mode = DRIVE if force > threshold else (BRAKE if force < -threshold else COAST)
        state[MODE] = mode
        if mode == DRIVE:
            throttle = min(force / max(drive_max, 1.0), 1.0)
        elif mode == BRAKE:
            # The largest demand is a full stop: full pressure, ABS holding the tyres at their peak
            # (through the brake's lag, the pressure for d_max alone would come a second late).
            brake = brake_max if u <= -d_max else min(-force / brake_per_mpa, brake_max)
        throttle = max(
            _jerk_limited(throttle, state[THROTTLE_EST], car.throttle_tau, drive_max, car.mass_kg, j_up, j_down), 0.0
        )
        if u > -emergency:  # an emergency brakes at once
            # Pressure beyond the largest deceleration's (a full stop, ABS at the tyres' peak)
            # moves no force along, so releasing it is no jerk: the limit counts from there.
            # Above it, the command brings the estimate down to it in one step (dead beat).
            est, d_felt = state[BRAKE_EST], d_max
            if a_meas < 0.0 and est * brake_per_mpa / car.mass_kg > ABS_GAP_MPS2 - a_meas:
                # The pressure asks far more than the car shows: a road slipperier than the largest
                # deceleration's, where ABS holds the tyres at less.
                d_felt = min(d_max, ROAD_DECEL_MARGIN_MPS2 - a_meas)
            felt = -wheel_force_demand(-d_felt, v, grade, car) / brake_per_mpa
            brake = _jerk_limited(brake, min(est, felt), car.brake_tau, brake_per_mpa, car.mass_kg, j_down, j_up)
            brake = max(brake, 0.0)
            if est > felt:
                brake = min(brake, max(est + (felt - est) / lag_share(ts, car.brake_tau), 0.0))
            # One pedal at a time: the other one's release (itself jerk limited) comes first, or
            # the two fight and their sum's jerk is twice the limit.
            if mode == BRAKE and throttle > 0.0:
                brake = 0.0
        else:
            throttle = 0.0
        if mode == DRIVE and brake > 0.0:
            throttle = 0.0
    # The actuators' lags held over one sample (exact for a first order lag and a held command).
    state[THROTTLE_EST] += (throttle - state[THROTTLE_EST]) * lag_share(ts, car.throttle_tau)
    state[BRAKE_EST] += (brake - state[BRAKE_EST]) * lag_share(ts, car.brake_tau)
    if holding:
        # A standing car's brake holds by static friction and moves no force along: releasing it
        # to drive off is no jerk, so the release is not rate limited.
        state[BRAKE_EST] = 0.0
    return throttle, brake, u


class SpeedPID:
    """The longitudinal controller: PID on speed error and the pedal split."""

    def __init__(
        self, settings: PIDSettings | None = None, sample_time_s: float = 0.1, car: VehicleParams | None = None
    ) -> None:
        self.settings = settings or PIDSettings()
        self.ts = sample_time_s
        self.state = np.zeros(PID_STATE_SIZE)
        self._law = self.settings.law()
        self._law_widened = self.settings.law(widened=True)
        self._car: KernelParams | None = kernel_params(car) if car is not None else None
        if self.settings.mode == "production" and self._car is None:
            raise ValueError("the production pedal logic needs the nominal car (car=...)")

    def reset(self) -> None:
        self.state[:] = 0.0
        self.output = 0.0

    def pedals(self, ctx: LongitudinalContext) -> tuple[float, float]:
        """Throttle and brake [MPa] for one step (:class:`~avctl.control.interfaces.LongitudinalLaw`)."""
        self.output, throttle, brake = self.step(ctx.v_ref_mps, ctx.meas.vx_mps, ctx.a_ref_mps2, ctx.grade_rad,
                                                 ctx.widened)  # fmt: skip
        return throttle, brake

    def diagnostics(self) -> dict[str, float]:
        """The PID's output at the last step (acceleration demand, or the paper's signed pedal)."""
        return {"pid_output": self.output}

    def step(self, v_ref: float, v: float, a_ref: float = 0.0, grade_rad: float = 0.0,
             widened: bool = False) -> tuple[float, float, float]:  # fmt: skip
        """Return (PID output, throttle, brake MPa) for reference ``v_ref`` and speed ``v`` [m/s],
        the reference's acceleration ``a_ref`` [m/s^2] and the map's grade [rad]; ``widened``: of a
        plan within the car's own limits (:meth:`PIDSettings.law`). The output is the acceleration
        demand [m/s^2] in production mode, the signed pedal in paper mode."""
        s = self.settings
        if s.mode == "production":
            law = self._law_widened if widened else self._law
            throttle, brake, u = production_step(
                self.state, v_ref - v, v_ref, a_ref, v, grade_rad, s.kp, s.ki, s.kd, law, self.ts, self._car,
                math.nan,  # the PID's own law: no measured acceleration
            )  # fmt: skip
            return u, throttle, brake
        u = pid_update(
            self.state,
            v_ref - v,
            a_ref,
            s.kp,
            s.ki,
            s.kd,
            s.derivative_filter_s,
            s.ff_gain,
            self.ts,
            -s.brake_max_mpa,
            1.0,
        )
        throttle, brake = pedal_split(u, s.brake_max_mpa)
        return u, throttle, brake


class AccelPedals:
    """The production pedal logic driven by an acceleration command (the joint MPC's): the
    command stands in for the feed-forward and the PID's gains are zero, so the coasting band,
    regeneration, the jerk limits, one pedal at a time and the standstill hold are the PID's own,
    and the comfort metrics mean the same for both controllers. ``ctx.a_ref_mps2`` is the
    command [m/s^2]."""

    def __init__(self, settings: PIDSettings, sample_time_s: float, car: VehicleParams) -> None:
        self.ts = sample_time_s
        self._law = settings.law().copy()
        self._law[1] = 1.0  # the command itself, whatever the PID's feed-forward gain
        self._law_widened = settings.law(widened=True)
        self._law_widened[1] = 1.0
        self._car = kernel_params(car)
        self.state = np.zeros(PID_STATE_SIZE)

    def reset(self) -> None:
        self.state[:] = 0.0

    def pedals(self, ctx: LongitudinalContext) -> tuple[float, float]:
        v = ctx.meas.vx_mps
        throttle, brake, _ = production_step(
            self.state, ctx.v_ref_mps - v, ctx.v_ref_mps, ctx.a_ref_mps2, v, ctx.grade_rad, 0.0, 0.0, 0.0,
            self._law_widened if ctx.widened else self._law, self.ts, self._car, ctx.meas.ax_mps2,
        )  # fmt: skip
        return throttle, brake
