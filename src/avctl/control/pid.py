"""The speed PID (eq. 16) and the pedal split: positive output -> throttle, negative -> brake.

Discrete parallel form at the controller's sample time ``Ts``::

    I_k = I_{k-1} + e_k Ts                       (held when clamping, see below)
    D_k = (tau D_{k-1} + (e_k - e_{k-1})) / (tau + Ts)   (derivative through a first-order filter)
    u_k = Kp e_k + Ki I_k + Kd D_k + k_ff a_ref,k

Anti-windup by clamping (conditional integration): the integrator does not integrate while the
output is saturated and the error would drive it further into saturation. The output range is
``[-brake_max_mpa, 1]``: above zero it is the throttle in [0, 1], below zero minus the brake pressure
in MPa ([code]'s convention; so a gain of 5 turns a 1 m/s overspeed into 5 MPa of braking).

The update is one compiled pure function, :func:`pid_update`, used by the closed loop through
:class:`SpeedPID` and by the swarm tuner's batch simulation alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from avctl.config import check_nonnegative, check_positive

# PID state vector layout: [integral, filtered derivative, previous error, started flag].
PID_STATE_SIZE = 4


@dataclass(frozen=True)
class PIDSettings:
    """Speed PID gains and options."""

    kp: float = 5.52
    """Proportional gain [1/(m/s)]. The paper's PSO result for the lane change."""
    ki: float = 0.0547
    """Integral gain [1/m]. The paper's PSO result for the lane change."""
    kd: float = 0.469
    """Derivative gain [s/m]. The paper's PSO result for the lane change."""
    derivative_filter_s: float = 0.1
    """Time constant of the derivative's first-order filter [s]. Assumed."""
    feedforward_gain: float = 0.0
    """Gain on the reference acceleration [1/(m/s^2)]; 0 (off) is the paper's setup."""
    brake_max_mpa: float = 5.0
    """Brake pressure at the negative saturation [MPa]. [code]."""

    def __post_init__(self) -> None:
        check_nonnegative(self, "kp", "ki", "kd", "derivative_filter_s", "feedforward_gain")
        check_positive(self, "brake_max_mpa")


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
def pedal_split(u, brake_max_mpa):  # type: ignore[no-untyped-def]
    """(throttle [0, 1], brake [MPa]) from the PID output's sign."""
    if u >= 0.0:
        return min(u, 1.0), 0.0
    return 0.0, min(-u, brake_max_mpa)


class SpeedPID:
    """The longitudinal controller: PID on speed error and the pedal split."""

    def __init__(self, settings: PIDSettings | None = None, sample_time_s: float = 0.1) -> None:
        self.settings = settings or PIDSettings()
        self.ts = sample_time_s
        self.state = np.zeros(PID_STATE_SIZE)

    def reset(self) -> None:
        self.state[:] = 0.0

    def step(self, v_ref: float, v: float, a_ref: float = 0.0) -> tuple[float, float, float]:
        """Return (PID output, throttle, brake MPa) for reference ``v_ref`` and speed ``v`` [m/s]."""
        s = self.settings
        u = pid_update(
            self.state,
            v_ref - v,
            a_ref,
            s.kp,
            s.ki,
            s.kd,
            s.derivative_filter_s,
            s.feedforward_gain,
            self.ts,
            -s.brake_max_mpa,
            1.0,
        )
        throttle, brake = pedal_split(u, s.brake_max_mpa)
        return u, throttle, brake
