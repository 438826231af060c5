"""The speed PID: the control law, anti-windup and the pedal split."""

from __future__ import annotations

import pytest

from avctl.control.pid import PIDSettings, SpeedPID


def test_proportional_and_integral_action():
    pid = SpeedPID(PIDSettings(kp=2.0, ki=0.5, kd=0.0), sample_time_s=0.1)
    u, throttle, brake = pid.step(10.0, 9.9)
    assert u == pytest.approx(2.0 * 0.1 + 0.5 * 0.1 * 0.1)
    assert (throttle, brake) == (pytest.approx(u), 0.0)
    u2, _, _ = pid.step(10.0, 9.9)
    assert u2 - u == pytest.approx(0.5 * 0.1 * 0.1)


def test_filtered_derivative_and_no_first_step_kick():
    pid = SpeedPID(PIDSettings(kp=0.0, ki=0.0, kd=0.1, derivative_filter_s=0.1), sample_time_s=0.1)
    assert pid.step(5.0, 0.0)[0] == 0.0  # no kick from the undefined previous error
    u = pid.step(5.0, -1.0)[0]  # the error rose by 1 m/s in one step: D = 1 / (tau + Ts)
    assert u == pytest.approx(0.1 * 1.0 / (0.1 + 0.1))
    u = pid.step(5.0, -1.0)[0]  # then decays with the filter: D = tau D_prev / (tau + Ts)
    assert u == pytest.approx(0.1 * 0.1 * 5.0 / 0.2)


def test_negative_output_brakes_in_mpa_and_saturates():
    pid = SpeedPID(PIDSettings(kp=5.0, ki=0.0, kd=0.0, brake_max_mpa=5.0))
    u, throttle, brake = pid.step(10.0, 10.4)
    assert (throttle, brake) == (0.0, pytest.approx(2.0))
    u, throttle, brake = pid.step(10.0, 15.0)
    assert (u, throttle, brake) == (-5.0, 0.0, 5.0)
    assert pid.step(20.0, 10.0)[1] == 1.0


def test_clamping_stops_integrator_windup():
    pid = SpeedPID(PIDSettings(kp=1.0, ki=1.0, kd=0.0), sample_time_s=0.1)
    for _ in range(100):  # 10 s saturated at full throttle
        pid.step(30.0, 10.0)
    assert pid.state[0] < 1.0  # without clamping it would hold 200 m
    # As soon as the error reverses the output leaves saturation at once.
    u, _, brake = pid.step(10.0, 10.5)
    assert u < 0 and brake > 0
