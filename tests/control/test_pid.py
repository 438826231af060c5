"""The speed PID: the paper's law, anti-windup and pedal split; the production pedal logic."""

from __future__ import annotations

import pytest

from avctl.control.pid import PIDSettings, SpeedPID


def test_proportional_and_integral_action():
    pid = SpeedPID(PIDSettings(mode="paper", kp=2.0, ki=0.5, kd=0.0), sample_time_s=0.1)
    u, throttle, brake = pid.step(10.0, 9.9)
    assert u == pytest.approx(2.0 * 0.1 + 0.5 * 0.1 * 0.1)
    assert (throttle, brake) == (pytest.approx(u), 0.0)
    u2, _, _ = pid.step(10.0, 9.9)
    assert u2 - u == pytest.approx(0.5 * 0.1 * 0.1)


def test_filtered_derivative_and_no_first_step_kick():
    pid = SpeedPID(PIDSettings(mode="paper", kp=0.0, ki=0.0, kd=0.1, derivative_filter_s=0.1), sample_time_s=0.1)
    assert pid.step(5.0, 0.0)[0] == 0.0  # no kick from the undefined previous error
    u = pid.step(5.0, -1.0)[0]  # the error rose by 1 m/s in one step: D = 1 / (tau + Ts)
    assert u == pytest.approx(0.1 * 1.0 / (0.1 + 0.1))
    u = pid.step(5.0, -1.0)[0]  # then decays with the filter: D = tau D_prev / (tau + Ts)
    assert u == pytest.approx(0.1 * 0.1 * 5.0 / 0.2)


def test_negative_output_brakes_in_mpa_and_saturates():
    pid = SpeedPID(PIDSettings(mode="paper", kp=5.0, ki=0.0, kd=0.0, brake_max_mpa=5.0))
    u, throttle, brake = pid.step(10.0, 10.4)
    assert (throttle, brake) == (0.0, pytest.approx(2.0))
    u, throttle, brake = pid.step(10.0, 15.0)
    assert (u, throttle, brake) == (-5.0, 0.0, 5.0)
    assert pid.step(20.0, 10.0)[1] == 1.0


def test_clamping_stops_integrator_windup():
    pid = SpeedPID(PIDSettings(mode="paper", kp=1.0, ki=1.0, kd=0.0), sample_time_s=0.1)
    for _ in range(100):  # 10 s saturated at full throttle
        pid.step(30.0, 10.0)
    assert pid.state[0] < 1.0  # without clamping it would hold 200 m
    # As soon as the error reverses the output leaves saturation at once.
    u, _, brake = pid.step(10.0, 10.5)
    assert u < 0 and brake > 0


# ---- the production law ---------------------------------------------------------------------------

import math  # noqa: E402

import numpy as np  # noqa: E402

from avctl.control.pid import wheel_force_demand  # noqa: E402
from avctl.vehicle.dynamics import kernel_params  # noqa: E402
from avctl.vehicle.params import GRAVITY_MPS2, load_vehicle  # noqa: E402

CAR = load_vehicle()


def production(**kw) -> SpeedPID:
    return SpeedPID(PIDSettings(**kw), 0.1, CAR)


def test_cruise_throttle_balances_drag_and_rolling_resistance():
    # No error, no reference acceleration: the throttle gives exactly eq. 1's resistance at 20 m/s
    # (once the jerk limit has let it rise), through the motor map at that speed.
    pid = production(kp=0.0, ki=0.0, kd=0.0, coast_band_mps2=0.0)
    for _ in range(30):
        _, throttle, brake = pid.step(20.0, 20.0)
    drag = 0.5 * CAR.air_density_kgm3 * CAR.drag_coefficient * CAR.frontal_area_m2 * 20.0**2
    rolling = CAR.rolling_resistance_coefficient * CAR.mass_kg * GRAVITY_MPS2
    omega_m = CAR.gear_ratio * 20.0 / CAR.wheel_radius_m
    drive_max = CAR.gear_ratio * min(CAR.motor_max_torque_nm, CAR.motor_max_power_w / omega_m) / CAR.wheel_radius_m
    assert brake == 0.0
    assert throttle == pytest.approx((drag + rolling) / drive_max, rel=1e-3)


def test_slope_compensation_and_braking_through_eq6():
    kp = kernel_params(CAR)
    # Downhill 5 %: holding speed needs the brakes, by the grade's force less the resistance.
    grade = -math.atan(0.05)
    pid = production(kp=0.0, ki=0.0, kd=0.0, coast_band_mps2=0.0)
    for _ in range(30):
        _, throttle, brake = pid.step(10.0, 10.0, 0.0, grade)
    force = wheel_force_demand(0.0, 10.0, grade, kp)
    assert force < 0 and throttle == 0.0
    assert brake == pytest.approx(-force * CAR.wheel_radius_m / kp.brake_nm_per_mpa_car, rel=1e-6)


def test_coasting_band_and_hysteresis_stop_pedal_chatter():
    # A demand oscillating inside the band between drive and brake never touches a pedal once
    # coasting; a paper-mode PID on the same errors reverses at every sign change.
    band = production(kp=1.0, ki=0.0, kd=0.0, coast_band_mps2=0.3, feedforward_gain=0.0)
    paper = SpeedPID(PIDSettings(mode="paper", kp=1.0, ki=0.0, kd=0.0), 0.1)
    # Resistance at 15 m/s is ~0.12 m/s^2 of the car's mass: errors of +-0.15 m/s stay in the band.
    v_ref = 15.0
    outs_band, outs_paper = [], []
    for k in range(40):
        v = v_ref + (0.15 if k % 4 < 2 else -0.15) - 0.12
        outs_band.append(band.step(v_ref, v)[1:])
        outs_paper.append(paper.step(v_ref, v)[1:])
    used_brake = any(b > 0 for _, b in outs_band[5:])
    used_throttle = any(t > 0 for t, _ in outs_band[5:])
    assert not (used_brake and used_throttle)
    assert any(b > 0 for _, b in outs_paper) and any(t > 0 for t, _ in outs_paper)


def test_pedal_commands_respect_the_jerk_limit_unless_emergency():
    pid = production(kp=5.0, ki=0.0, kd=0.0, jerk_max_mps3=3.0)
    _, throttle, _ = pid.step(30.0, 10.0)  # a 20 m/s error asks for the full throttle at once
    omega_m = CAR.gear_ratio * 10.0 / CAR.wheel_radius_m
    drive_max = CAR.gear_ratio * min(CAR.motor_max_torque_nm, CAR.motor_max_power_w / omega_m) / CAR.wheel_radius_m
    # From a throttle at rest the lag's first rate is cmd / tau; the force's rate stays 3 m/s^3 x m.
    assert throttle * drive_max / CAR.throttle_time_constant_s == pytest.approx(3.0 * CAR.mass_kg, rel=1e-9)
    stop = production(kp=5.0, ki=0.0, kd=0.0)
    _, _, brake = stop.step(0.0, 10.0)  # 10 m/s too fast: beyond the emergency deceleration
    # At once, and at full pressure: the largest demand is a full stop, ABS holding the tyres.
    assert brake == stop.settings.brake_max_mpa
    # Below the largest demand the pressure is eq. 6's for the demand over the nominal car.
    kp = kernel_params(CAR)
    hard = production(kp=1.0, ki=0.0, kd=0.0)
    _, _, brake = hard.step(10.0, 16.0)  # 6 m/s too fast: 6 m/s^2, an emergency short of the limit
    need = -wheel_force_demand(-6.0, 16.0, 0.0, kp) * CAR.wheel_radius_m
    assert brake == pytest.approx(need / kp.brake_nm_per_mpa_car, rel=1e-9)


def test_standstill_is_held_on_the_brake():
    pid = production()
    for _ in range(5):
        _, throttle, brake = pid.step(0.0, 0.0)
    assert (throttle, brake) == (0.0, pid.settings.standstill_brake_mpa)
    assert np.all(pid.state[:1] == 0.0)  # no integrator wound up while standing
    # Driving off releases the holding brake at once (a standing car feels no jerk from it).
    _, throttle, brake = pid.step(5.0, 0.0)
    assert brake == 0.0 and throttle > 0.0


def test_the_hold_outweighs_a_throttle_still_lagging_off():
    from avctl.control.pid import THROTTLE_EST

    kp = kernel_params(CAR)
    pid = production()
    pid.step(0.0, 0.0)
    pid.state[THROTTLE_EST] = 0.5  # the car just pulled away: its throttle is still half open
    _, throttle, brake = pid.step(0.0, 0.0)
    # The holding pressure plus the pressure whose torque matches that throttle's at rest (the
    # motor's full torque through the gear, times the throttle).
    assert throttle == 0.0
    assert brake == pytest.approx(pid.settings.standstill_brake_mpa + 0.5 * kp.gear_ratio * kp.motor_max_torque
                                  / kp.brake_nm_per_mpa_car, rel=1e-9)  # fmt: skip


def test_production_mode_needs_the_nominal_car():
    with pytest.raises(ValueError, match="nominal car"):
        SpeedPID(PIDSettings(), 0.1)
    with pytest.raises(ValueError, match="mode"):
        PIDSettings(mode="bang-bang")  # type: ignore[arg-type]


def test_the_feed_forward_is_the_production_modes_not_the_papers():
    assert PIDSettings(mode="paper").ff_gain == 0.0  # eq. 16 has none
    assert PIDSettings(mode="production").ff_gain == 1.0
    assert PIDSettings(mode="paper", feedforward_gain=0.5).ff_gain == 0.5
    with pytest.raises(ValueError, match="feedforward_gain"):
        PIDSettings(feedforward_gain=-1.0)
    with pytest.raises(ValueError, match="feedforward_preview_s"):
        PIDSettings(feedforward_preview_s=-0.1)


def test_clamping_holds_the_integrator_at_the_lower_limit_too():
    pid = SpeedPID(PIDSettings(mode="paper", kp=1.0, ki=1.0, kd=0.0), sample_time_s=0.1)
    for _ in range(50):  # 5 s far too fast: the output sits at full braking
        pid.step(10.0, 30.0)
    assert pid.state[0] > -1.0  # the integral did not wind down with the error
    u, throttle, _ = pid.step(30.0, 29.5)  # the error reverses: the brake lets go at once
    assert u > 0 and throttle > 0


def test_the_brake_estimate_follows_the_brake_lag():
    """The jerk limit holds each pedal command near the actuator's estimated state; that estimate
    is the nominal brake's first-order lag driven by the commands sent."""
    pid = production(kp=1.0, ki=0.0, kd=0.0)
    _, _, brake = pid.step(15.0, 16.0)  # 1 m/s too fast: a braking demand below the emergency one
    assert brake > 0
    from avctl.control.pid import BRAKE_EST

    expected = brake * (1.0 - math.exp(-0.1 / CAR.brake_time_constant_s))
    assert pid.state[BRAKE_EST] == pytest.approx(expected, rel=1e-12)


def test_one_pedal_at_a_time_after_a_hard_stop():
    """A hard brake, then a demand to drive: the throttle waits until the (jerk limited) brake
    command is back to zero; the two never fight."""
    pid = production()
    for _ in range(10):
        pid.step(5.0, 12.0)  # 7 m/s too fast: braking hard
    both = []
    for _ in range(40):
        _, throttle, brake = pid.step(15.0, 6.0)  # now far too slow
        both.append(throttle > 0.0 and brake > 0.0)
    assert not any(both)
    assert throttle > 0.0 and brake == 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_saturated_integral_unwinds_once_the_error_pulls_back(sign):
    # The integral alone holds the output beyond its limit; the error turns to pull it back:
    # the integral moves with that error (the clamp stops only a windup further into saturation).
    from avctl.control.pid import PID_STATE_SIZE, pid_update

    state = np.zeros(PID_STATE_SIZE)
    state[0], state[2], state[3] = sign * 50.0, -sign * 0.5, 1.0
    u = pid_update(state, -sign * 0.5, 0.0, 1.0, 1.0, 0.0, 0.1, 0.0, 0.1, -1.0, 1.0)
    assert u == sign * 1.0  # still saturated
    assert state[0] == pytest.approx(sign * (50.0 - 0.05))  # ... and unwinding
    # The same error further into saturation does not wind it up.
    state[0] = sign * 50.0
    pid_update(state, sign * 0.5, 0.0, 1.0, 1.0, 0.0, 0.1, 0.0, 0.1, -1.0, 1.0)
    assert state[0] == sign * 50.0


def test_the_joint_pedals_release_at_once_the_pressure_a_slippery_road_does_not_take():
    """Braking at full pressure (a dry road's 10 m/s^2) on a road whose ABS holds the car at
    4 m/s^2, the command turns to driving: with the measured deceleration given, the pressure
    above 4.5 m/s^2's goes at once, and the rest at the jerk limit; without it (the PID's own law)
    the release starts from the full pressure. Where the car shows what the pressure asks, the
    measurement changes nothing."""
    from avctl.control.pid import BRAKE, BRAKE_EST, MODE, PID_STATE_SIZE, production_step

    car = kernel_params(load_vehicle())
    law = PIDSettings().law().copy()
    law[1] = 1.0
    per_mpa = car.brake_nm_per_mpa_car / car.wheel_radius  # N per MPa
    full = 10.0 * car.mass_kg / per_mpa  # the pressure of 10 m/s^2

    def brake_after(a_meas: float, pressure: float = full) -> float:
        state = np.zeros(PID_STATE_SIZE)
        state[MODE], state[BRAKE_EST] = BRAKE, pressure
        return production_step(state, 0.0, 10.0, 1.0, 10.0, 0.0, 0.0, 0.0, 0.0, law, 0.1, car, a_meas)[1]

    told, untold = brake_after(-4.0), brake_after(math.nan)
    assert told * per_mpa / car.mass_kg < 4.5  # the pressure for 4.5 m/s^2, then the jerk-limited release
    assert untold > 2.0 * told
    moderate = 3.0 * car.mass_kg / per_mpa  # 3 m/s^2 asked, 3 shown: no tyre at its limit
    assert brake_after(-3.0, moderate) == brake_after(math.nan, moderate)


def test_a_car_above_its_plan_brakes_no_harder_than_the_jerk_limited_release_takes_back():
    """The feedback's braking beyond the plan's is at most ``sqrt(2 j e)`` (or the free 2 m/s^2):
    4 m/s too fast, 4.9 m/s^2, not the PID's saturation at 10 (an emergency stop, released at
    3 m/s^3 over 3 s, 15 m/s of speed). A stop is not capped; the joint MPC's command, the
    feed-forward of gains of zero, never is."""
    from avctl.control.pid import APPROACH_FREE_DECEL_MPS2, approach_decel

    assert approach_decel(4.0, 3.0) == pytest.approx(math.sqrt(24.0))
    assert approach_decel(0.1, 3.0) == APPROACH_FREE_DECEL_MPS2
    pid = production(kp=10.0, ki=0.0, kd=0.0)
    assert pid.step(10.0, 14.0)[0] == pytest.approx(-math.sqrt(24.0))
    pid = production(kp=10.0, ki=0.0, kd=0.0)
    assert pid.step(10.0, 14.0, a_ref=-1.5)[0] == pytest.approx(-1.5 - math.sqrt(24.0))  # beyond the plan's own
    pid = production(kp=10.0, ki=0.0, kd=0.0)
    assert pid.step(10.0, 10.1)[0] == pytest.approx(-1.0)  # within the free deceleration: the PID's own
    stop = production(kp=10.0, ki=0.0, kd=0.0)
    assert stop.step(0.0, 4.0)[0] == -stop.settings.decel_max_mps2  # a stop at the PID's saturation
    command = production(kp=0.0, ki=0.0, kd=0.0, feedforward_gain=1.0)
    assert command.step(10.0, 14.0, a_ref=-9.0)[0] == -9.0


def test_the_iso_double_lane_change_entered_too_fast_slows_to_its_plan_not_to_a_stop():
    """ISO 3888-2 starts at 70 km/h, 4 m/s above the speed the planner asks for there: the car
    brakes down to the plan and keeps to it (before the approach cap it stood still 24 m on)."""
    from avctl.sim.loop import run

    res = run("iso3888-2", "e-mpc", None, [], 0)
    v, v_ref = res.trace["vx_mps"].to_numpy(), res.trace["v_ref_mps"].to_numpy()
    assert res.status == "ok"
    assert np.min(v - v_ref) > -2.0 and np.min(v) > 4.0
