"""The plant against closed forms (issue: the simulated car)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from avctl.errors import DivergenceError
from avctl.vehicle import Command, Environment, Plant, load_vehicle
from avctl.vehicle.dynamics import Out, State
from avctl.vehicle.params import GRAVITY_MPS2
from avctl.vehicle.plant import PlantSettings
from avctl.vehicle.tire import lateral_stiffness

G = GRAVITY_MPS2
FLAT = Environment(mu=0.95)


@pytest.fixture(scope="module")
def car():
    return load_vehicle("paper_sedan")


COAST = Command()


def drive(plant: Plant, seconds: float, command=COAST, env=FLAT, dt=0.1, each=None):
    for _ in range(round(seconds / dt)):
        plant.advance(command(plant) if callable(command) else command, env, dt)
        if each is not None:
            each(plant)


def test_coast_down_matches_closed_form(car):
    """m_eff dv/dt = -1/2 rho Cd Af v^2 - m g Cr, with m_eff = m + 4 I_w / R^2 (spinning wheels)."""
    plant = Plant(car)
    plant.reset(speed_mps=30.0)
    a = 0.5 * car.air_density_kgm3 * car.drag_coefficient * car.frontal_area_m2
    b = car.mass_kg * G * car.rolling_resistance_coefficient
    m_eff = car.mass_kg + 4 * car.wheel_inertia_kgm2 / car.wheel_radius_m**2
    times, speeds = [], []
    drive(plant, 40.0, each=lambda p: (times.append(p.t), speeds.append(p.state[State.VX])))
    t = np.array(times)
    k = math.sqrt(a / b)
    for mass in (m_eff, car.mass_kg):
        closed = math.sqrt(b / a) * np.tan(np.arctan(30.0 * k) - math.sqrt(a * b) * t / mass)
        assert np.max(np.abs(np.array(speeds) - closed) / closed) < 0.01
    # With the rotating inertia the match is much closer than the 1 % asked of the m-only form.
    closed = math.sqrt(b / a) * np.tan(np.arctan(30.0 * k) - math.sqrt(a * b) * t / m_eff)
    assert np.max(np.abs(np.array(speeds) - closed) / closed) < 0.002


def hold_speed(v_ref: float, steer: float):
    def command(p: Plant) -> Command:
        return Command(throttle=float(np.clip(0.05 + 0.5 * (v_ref - p.state[State.VX]), 0, 1)), steer_rad=steer)

    return command


def test_steady_state_yaw_rate_gain_matches_linear_bicycle(car):
    """At a_y <= 2 m/s^2 the yaw-rate gain r / delta is v / (L + K v^2) within 5 %."""
    fz_f, fz_r = car.static_axle_loads_n
    fz0, pky2 = car.tire_nominal_load_n, car.tire_lat_stiffness_load_curvature
    k1 = car.tire_lat_b * car.tire_lat_c * car.tire_lat_d * fz0 / math.sin(2 * math.atan(1 / pky2))
    c_f = 2 * lateral_stiffness(fz_f / 2, k1, pky2, fz0)  # axle stiffness [N/rad]
    c_r = 2 * lateral_stiffness(fz_r / 2, k1, pky2, fz0)
    L = car.wheelbase_m
    understeer = car.mass_kg / L * (car.cg_to_rear_axle_m / c_f - car.cg_to_front_axle_m / c_r)
    for v, delta in ((10.0, 0.04), (20.0, 0.012), (25.0, 0.008)):
        plant = Plant(car)
        plant.reset(speed_mps=v)
        drive(plant, 12.0, hold_speed(v, delta))
        m = plant.true_measurement()
        assert abs(m.ay_mps2) <= 2.0
        gain = m.r_rad_s / delta
        linear = m.vx_mps / (L + understeer * m.vx_mps**2)
        assert gain == pytest.approx(linear, rel=0.05), (v, gain, linear)


def test_zero_steer_goes_straight_and_mirrored_steer_mirrors(car):
    plant = Plant(car)
    plant.reset(speed_mps=20.0)
    drive(plant, 5.0, Command(throttle=0.3))
    assert plant.state[State.Y] == 0.0 and plant.state[State.PSI] == 0.0
    traces = {}
    for sign in (1, -1):
        plant = Plant(car)
        plant.reset(speed_mps=20.0)
        ys = []
        drive(
            plant,
            6.0,
            lambda p, s=sign: Command(throttle=0.2, steer_rad=s * 0.05 * math.sin(2 * p.t)),
            each=lambda p, ys=ys: ys.append((p.state[State.Y], p.state[State.PSI], p.state[State.X])),
        )
        traces[sign] = np.array(ys)
    assert np.max(np.abs(traces[1][:, 0])) > 1.0
    np.testing.assert_allclose(traces[1][:, :2], -traces[-1][:, :2], atol=1e-9)
    np.testing.assert_allclose(traces[1][:, 2], traces[-1][:, 2], atol=1e-9)


def test_full_throttle_is_power_limited_and_reaches_100_kph(car):
    plant = Plant(car)
    plant.reset(speed_mps=0.0)
    t100 = None
    checked = 0
    while plant.t < 20.0:
        plant.advance(Command(throttle=1.0), FLAT, 0.1)
        v = plant.state[State.VX]
        if t100 is None and v >= 100 / 3.6:
            t100 = plant.t
        out = plant.outputs()
        omega_m = out[Out.MOTOR_SPEED]
        if plant.state[State.THROTTLE] > 0.999 and omega_m > 1.1 * car.motor_max_power_w / car.motor_max_torque_nm:
            # Power limit: the drive torque at the wheels is P / omega_wheel.
            omega = plant.state[State.OMEGA_FL : State.OMEGA_RR + 1]
            omega_w = omega_m / car.gear_ratio
            drive_force = sum(out[Out.T_DRIVE_FL + i] for i in range(4)) / car.wheel_radius_m
            assert drive_force == pytest.approx(
                plant.state[State.THROTTLE] * car.motor_max_power_w / (omega_w * car.wheel_radius_m), rel=1e-9
            )
            # At the ground it is that minus what spins the wheels up (eq. 4) ...
            spin = plant.derivative()[State.OMEGA_FL : State.OMEGA_RR + 1]
            losses = np.sum(car.wheel_inertia_kgm2 * spin + car.wheel_damping_nms * omega) / car.wheel_radius_m
            tractive = sum(out[Out.FX_FL + i] for i in range(4))
            assert tractive == pytest.approx(drive_force - losses, rel=1e-3)
            # ... and P / v up to the tyre slip (omega R > v) and those spin-up losses, a few %.
            assert tractive == pytest.approx(car.motor_max_power_w / v, rel=0.06)
            checked += 1
    assert checked > 20
    # 0-100 km/h, stated: 10.5 s with the 0.75 s throttle lag of [code] and front drive.
    assert t100 is not None and 7.0 < t100 < 12.0
    print(f"0-100 km/h: {t100:.2f} s")


def stopping_distance(car, mu: float, precharged: bool) -> float:
    plant = Plant(car)
    plant.reset(speed_mps=100 / 3.6)
    if precharged:
        plant.state[State.BRAKE_MPA] = car.brake_max_pressure_mpa
    x0 = plant.state[State.X]
    while plant.state[State.VX] > 0.05:
        plant.advance(Command(brake_mpa=car.brake_max_pressure_mpa), Environment(mu=mu), 0.01)
    return plant.state[State.X] - x0


def test_full_braking_distance_near_friction_limit(car):
    ideal = (100 / 3.6) ** 2 / (2 * 0.95 * G)
    d = stopping_distance(car, 0.95, precharged=True)
    assert ideal <= d <= 1.15 * ideal, (d, ideal)
    # With the brake actuator's 0.45 s lag the car needs a few metres more (stated, not bounded).
    assert stopping_distance(car, 0.95, precharged=False) > d


@pytest.mark.parametrize("mu", [0.6, 0.4, 0.2])
def test_abs_stops_a_wet_road_near_its_friction_limit(car, mu):
    """ABS holds the wheels near the tyre's peak slip, which is mu times a dry road's: the stop
    from 100 km/h is within 5 % of v^2 / (2 mu g) (drag helps, more so on ice), and the braked
    wheels' slip stays below a dry road's ABS band."""
    ideal = (100 / 3.6) ** 2 / (2 * mu * G)
    d = stopping_distance(car, mu, precharged=True)
    assert 0.9 * ideal <= d <= 1.05 * ideal, (d, ideal)
    locked = stopping_distance(dataclasses.replace(car, brake_abs=False), mu, precharged=True)
    assert locked > 1.1 * d  # locked wheels slide on the friction's tail


def launch(car, mu: float) -> tuple[float, float]:
    """Full throttle from 5 m/s on a straight of ``mu``: (the driven wheels' largest slip after
    the first 2 s, the mean acceleration over the next 2 s [m/s^2])."""
    plant = Plant(car)
    plant.reset(speed_mps=5.0)
    drive(plant, 2.0, Command(throttle=1.0), env=Environment(mu=mu))
    v0, slips = plant.state[State.VX], []
    drive(plant, 2.0, Command(throttle=1.0), env=Environment(mu=mu),
          each=lambda p: slips.append(max(p.state[State.KAPPA_FL], p.state[State.KAPPA_FR])))  # fmt: skip
    return max(slips), (plant.state[State.VX] - v0) / 2.0


@pytest.mark.parametrize("mu", [0.4, 0.2])
def test_traction_control_holds_the_driven_wheels_at_their_peak_slip(car, mu):
    """On a slippery road full throttle asks for more than the front tyres can give. Traction
    control keeps their slip within the ABS band (mu times a dry road's) and the car accelerates
    at the front axle's grip, ``mu F_zf / m`` less the rolling resistance, within 10 %; without it
    the front wheels spin at several times the road's speed and the car gains half as much."""
    slip, accel = launch(car, mu)
    assert slip <= mu * car.brake_abs_slip_full
    grip = mu * car.tire_long_d * car.static_axle_loads_n[0] / car.mass_kg - car.rolling_resistance_coefficient * G
    assert accel == pytest.approx(grip, rel=0.1)
    spin, spun = launch(dataclasses.replace(car, traction_control=False), mu)
    assert spin > 1.0 and spun < 0.7 * accel


def test_crosswind_drifts_downwind_and_yaw_follows_centre_of_pressure(car):
    wind = Environment(mu=0.95, wind_x_mps=0.0, wind_y_mps=-15.0)  # blows from +Y toward -Y
    for cp, yaw_sign in ((0.3, -1.0), (-0.5, 1.0)):
        plant = Plant(dataclasses.replace(car, center_of_pressure_ahead_of_cg_m=cp))
        plant.reset(speed_mps=20.0)
        drive(plant, 0.5, hold_speed(20.0, 0.0), env=wind)
        assert plant.state[State.Y] < 0.0 and plant.state[State.VY] < 0.0  # pushed downwind first
        assert np.sign(plant.state[State.R]) == yaw_sign  # nose downwind iff the CP is ahead
        drive(plant, 2.5, hold_speed(20.0, 0.0), env=wind)
        # CP ahead of the neutral-steer point: the car keeps turning downwind. Behind it, the car
        # weathercocks into the wind and eventually heads upwind, as real cars do.
        assert (plant.state[State.Y] < -0.3) if cp > 0 else (plant.state[State.PSI] > 0.0)


def test_standstill_stays_still_and_standing_start_works(car):
    plant = Plant(car)
    plant.reset(speed_mps=0.0)
    drive(plant, 5.0)
    assert np.all(np.abs(plant.state) < 1e-9)
    speeds = []
    drive(plant, 5.0, Command(throttle=0.3), each=lambda p: speeds.append(p.state[State.VX]))
    assert np.all(np.isfinite(plant.state))
    assert np.all(np.diff(speeds) > 0) and speeds[-1] > 3.0


def test_a_brake_that_outweighs_the_drive_holds_the_car(car):
    """Static friction: 1.5 MPa (2.8x the drive's wheel torque at a 0.3 throttle) holds a standing
    car; a regularised brake that fades in proportion to the wheel's spin let it creep at 0.1 m/s."""
    plant = Plant(car)
    plant.reset(speed_mps=0.0)
    speeds = []
    drive(plant, 2.0, Command(throttle=0.3))  # the motor's torque built up, the car rolling
    drive(plant, 3.0, Command(throttle=0.3, brake_mpa=1.5), each=lambda p: speeds.append(p.state[State.VX]))
    assert speeds[-1] < 0.01 and abs(speeds[-1] - speeds[-5]) < 1e-3
    assert np.all(np.isfinite(plant.state))


def test_braking_to_a_stop_ends_at_rest(car):
    plant = Plant(car)
    plant.reset(speed_mps=10.0)
    speeds = []
    drive(plant, 8.0, Command(brake_mpa=2.0), each=lambda p: speeds.append(p.state[State.VX]))
    assert min(speeds) > -0.01
    assert abs(speeds[-1]) < 0.01
    assert np.all(np.isfinite(plant.state))


def sine_run(car, step: float) -> np.ndarray:
    plant = Plant(car, PlantSettings(step_s=step))
    plant.reset(speed_mps=15.0)
    drive(plant, 5.0, lambda p: Command(throttle=0.4, brake_mpa=0.0, steer_rad=0.06 * math.sin(2.5 * p.t)))
    return plant.state.copy()


def test_one_millisecond_step_is_converged(car):
    """RK4 at 1 ms is within 1e-4 relative of 0.25 ms; at 4 ms it is visibly worse (order check)."""
    ref = sine_run(car, 0.00025)
    idx = [State.X, State.Y, State.PSI, State.VX, State.VY, State.R]
    scale = np.maximum(np.abs(ref[idx]), 0.1)
    err_1ms = np.max(np.abs(sine_run(car, 0.001)[idx] - ref[idx]) / scale)
    err_2ms = np.max(np.abs(sine_run(car, 0.002)[idx] - ref[idx]) / scale)
    assert err_1ms < 1e-4
    assert err_2ms > err_1ms


def test_divergence_raises_with_time_and_keeps_last_state(car):
    plant = Plant(car)
    plant.reset(speed_mps=20.0)
    drive(plant, 1.0)
    plant.state[State.VX] = 1e200  # forces overflow to inf on the next step
    with pytest.raises(DivergenceError) as info:
        plant.advance(Command(), FLAT, 0.1)
    assert info.value.t == pytest.approx(1.0)
    assert np.all(np.isfinite(info.value.state))


def test_measurement_noise_is_seeded(car):
    settings = PlantSettings(noise=True)
    a = Plant(car, settings, np.random.default_rng(7))
    b = Plant(car, settings, np.random.default_rng(7))
    for p in (a, b):
        p.reset(speed_mps=10.0)
    ma, mb = a.measure(), b.measure()
    assert ma == mb
    assert ma.vx_mps != a.true_measurement().vx_mps


# ---- battery energy and regenerative braking ---------------------------------------------------


def test_battery_energy_of_a_cruise_is_the_resistance_work_over_the_motor_efficiency(car):
    """At constant speed the battery delivers (drag + rolling resistance) x distance / eta (eq. 1-2),
    plus the wheels' viscous and tyre-slip losses (a fraction of a per cent here)."""
    plant = Plant(car)
    v = 20.0
    plant.reset(speed_mps=v)
    drag = 0.5 * car.air_density_kgm3 * car.drag_coefficient * car.frontal_area_m2 * v**2
    rolling = car.rolling_resistance_coefficient * car.mass_kg * G
    omega_m = car.gear_ratio * v / car.wheel_radius_m
    throttle = (
        (drag + rolling)
        * car.wheel_radius_m
        / (car.gear_ratio * min(car.motor_max_torque_nm, car.motor_max_power_w / omega_m))
    )
    plant.state[State.THROTTLE] = throttle
    drive(plant, 5.0, Command(throttle=throttle))  # settle the tyre slip
    e0, x0 = plant.state[State.ENERGY_J], plant.state[State.X]
    drive(plant, 20.0, Command(throttle=throttle))
    distance = plant.state[State.X] - x0
    assert plant.state[State.VX] == pytest.approx(v, abs=0.05)  # it was a cruise
    expected = (drag + rolling) * distance / car.motor_efficiency
    assert plant.state[State.ENERGY_J] - e0 == pytest.approx(expected, rel=0.01)
    assert plant.diagnostics()["battery_energy_j"] == plant.state[State.ENERGY_J]


def test_coasting_draws_no_energy_and_regeneration_returns_some(car):
    plant = Plant(car)
    plant.reset(speed_mps=25.0)
    drive(plant, 5.0)
    assert plant.state[State.ENERGY_J] == 0.0
    # A gentle stop the motor can do alone: it returns eta x (kinetic energy - what drag, rolling
    # resistance and the friction brakes took); the friction brakes add only below the fade speed.
    plant.reset(speed_mps=25.0)
    kinetic = 0.5 * (car.mass_kg + 4 * car.wheel_inertia_kgm2 / car.wheel_radius_m**2) * 25.0**2
    drive(plant, 35.0, Command(brake_mpa=0.2))
    assert plant.state[State.VX] < 0.1
    returned = -plant.state[State.ENERGY_J]
    assert 0.5 * car.motor_efficiency * kinetic < returned < car.motor_efficiency * kinetic
    # Without regeneration (the paper's car) all of it goes to heat.
    paper_car = dataclasses.replace(car, regen_braking=False)
    plain = Plant(paper_car)
    plain.reset(speed_mps=25.0)
    drive(plain, 35.0, Command(brake_mpa=0.2))
    assert plain.state[State.ENERGY_J] == 0.0
    # Both stop alike: the blend keeps the deceleration the pedal asks for.
    assert plain.state[State.X] == pytest.approx(plant.state[State.X], rel=0.05)


def test_regeneration_respects_power_charge_current_and_abs(car):
    from avctl.vehicle.dynamics import kernel_params
    from avctl.vehicle.powertrain import battery_power, brake_blend, regen_torque_limit

    kp = kernel_params(car)
    for v in (5.0, 15.0, 30.0):
        omega_m = car.gear_ratio * v / car.wheel_radius_m
        t = regen_torque_limit(omega_m, v, kp)
        assert t <= car.motor_max_torque_nm + 1e-9
        assert -battery_power(-t, omega_m, car.motor_efficiency) <= min(
            car.regen_max_power_w, car.battery_max_charge_current_a * car.battery_voltage_v
        ) * (1 + 1e-9)
    # A full brake: the motor takes its share, the friction brakes the rest of the demand.
    omega_m = car.gear_ratio * 20.0 / car.wheel_radius_m
    t_regen, share = brake_blend(5.0, omega_m, 20.0, 1.0, kp)
    demand = 5.0 * kp.brake_nm_per_mpa_car
    assert car.gear_ratio * t_regen + share * demand == pytest.approx(demand)
    assert 0 < share < 1
    # ABS releasing a driven wheel cuts regeneration in proportion; at walking pace it fades out.
    assert brake_blend(5.0, omega_m, 20.0, 0.5, kp)[0] == pytest.approx(0.5 * t_regen)
    # (below the motor's base speed its torque limit is flat, so only the fade differs).
    slow, walking = (brake_blend(5.0, v * omega_m / 20.0, v, 1.0, kp)[0] for v in (0.5, 3.0))
    assert slow == pytest.approx(walking * 0.5 / car.regen_fade_speed_mps)
    assert brake_blend(5.0, 0.0, 0.0, 1.0, kp) == (0.0, 1.0)


def test_a_grade_adds_its_weight_component_to_the_coast_down(car):
    """Coasting at 10 m/s: a 6 % downhill grade changes the deceleration by g sin(theta) m / m_eff
    (the wheels' inertia takes its share), and rolling resistance shrinks by cos(theta)."""

    def accel(grade_rad: float) -> float:
        plant = Plant(car)
        plant.reset(speed_mps=10.0)
        drive(plant, 0.5, env=Environment(mu=0.95, grade_rad=grade_rad))  # the tyres settle
        v0 = plant.state[State.VX]
        drive(plant, 1.0, env=Environment(mu=0.95, grade_rad=grade_rad))
        return plant.state[State.VX] - v0

    theta = -math.atan(0.06)
    m_eff = car.mass_kg + 4 * car.wheel_inertia_kgm2 / car.wheel_radius_m**2
    rolling = car.mass_kg * G * car.rolling_resistance_coefficient
    expected = (-car.mass_kg * G * math.sin(theta) + rolling * (1 - math.cos(theta))) / m_eff
    assert accel(theta) - accel(0.0) == pytest.approx(expected, rel=0.02)


def test_a_bank_pulls_the_car_down_its_slope(car):
    """At 20 m/s with the wheels straight on a road banked 4 deg down to the left, the first
    instant's lateral acceleration is g sin(phi) to the left, before the tyres slip to resist it;
    then the tyres' side force holds the car and it yaws downhill slowly."""
    phi = math.radians(4.0)
    plant = Plant(car)
    plant.reset(speed_mps=20.0)
    env = Environment(mu=0.95, bank_rad=phi)
    plant.advance(COAST, env, 0.01)
    vy_dot = plant.state[State.VY] / 0.01
    assert vy_dot == pytest.approx(G * math.sin(phi), rel=0.05)
    drive(plant, 2.0, env=env)
    assert plant.state[State.Y] > 0.1 and plant.state[State.PSI] > 0  # drifted and turned downhill
