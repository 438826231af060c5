"""CommonRoad's vehicle models behind our plant interface (skipped without the extra)."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("vehiclemodels")

from avctl.sim.loop import run  # noqa: E402
from avctl.vehicle import Command, Environment, load_vehicle  # noqa: E402
from avctl.vehicle.commonroad import CommonRoadPlant, controller_view  # noqa: E402

CAR = load_vehicle()


@pytest.mark.parametrize("model", ["mb", "std"])
def test_zero_steer_goes_nearly_straight(model):
    # Their Pacejka set has lateral shifts (conicity, ply steer): the car drifts a centimetre in 30 m.
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=15.0)
    for _ in range(20):
        plant.advance(Command(throttle=0.2), Environment(), 0.1)
    m = plant.true_measurement()
    assert abs(m.y_m) < 0.05 and abs(m.psi_rad) < 0.005 and m.vx_mps > 15.0


@pytest.mark.parametrize("model", ["mb", "std"])
def test_steering_command_reaches_the_wheels_through_our_actuator(model):
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=15.0)
    plant.advance(Command(steer_rad=0.02), Environment(), 0.02)
    assert 0.0 < plant.true_measurement().delta_rad < 0.02 * 0.5  # lagged and rate limited
    for _ in range(10):
        plant.advance(Command(steer_rad=0.02), Environment(), 0.1)
    m = plant.true_measurement()
    assert m.delta_rad == pytest.approx(0.02, abs=1e-4)
    assert m.r_rad_s > 0.1 and m.ay_mps2 > 1.5  # a left turn


@pytest.mark.parametrize("model", ["mb", "std"])
def test_pedals_go_through_our_powertrain(model):
    """Full throttle at 15 m/s: their acceleration is our motor's force minus drag and rolling, over m."""
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=15.0)
    for _ in range(30):  # the throttle lag settles
        plant.advance(Command(throttle=1.0), Environment(), 0.1)
    v0 = plant.true_measurement().vx_mps
    plant.advance(Command(throttle=1.0), Environment(), 0.1)
    v1 = plant.true_measurement().vx_mps
    kernel, m = plant.kernel, plant.m
    v = 0.5 * (v0 + v1)
    omega_m = kernel.gear_ratio * v / kernel.wheel_radius
    force = min(kernel.motor_max_torque, kernel.motor_max_power / omega_m) * kernel.gear_ratio / kernel.wheel_radius
    drag = 0.5 * kernel.air_density_kgm3 * kernel.drag_coefficient * kernel.frontal_area_m2 * v**2
    # Their wheels take the torque m R a and spin up with it: 4 I_w / R^2 more mass to accelerate.
    m_eff = m + 4 * float(plant.p.I_y_w) / float(plant.p.R_w) ** 2
    expected = (force - drag - kernel.rolling_resistance * m * 9.81) / m_eff
    assert (v1 - v0) / 0.1 == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("model", ["mb", "std"])
def test_crosswind_pushes_downwind(model):
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=20.0)
    for _ in range(20):
        plant.advance(Command(throttle=0.15), Environment(wind_y_mps=-15.0), 0.1)
    m = plant.true_measurement()
    assert m.y_m < -0.2 and m.psi_rad < 0  # downwind, nose turned downwind (CP ahead of the CG)


@pytest.mark.parametrize("model", ["mb", "std"])
def test_a_banked_road_pulls_the_car_downhill(model):
    # 5 deg of bank sloping down to the right, wheels straight: gravity's 0.85 m/s^2 along the body
    # side-slips the car to the right until the tyres' slip holds it (our plant: -0.065 m/s after 1 s).
    def lateral_after_1s(bank_deg):
        plant = CommonRoadPlant(CAR, model=model)
        plant.reset(speed_mps=15.0)
        for _ in range(10):
            plant.advance(Command(throttle=0.2), Environment(bank_rad=math.radians(bank_deg)), 0.1)
        return plant.true_measurement().vy_mps

    drift = lateral_after_1s(-5.0) - lateral_after_1s(0.0)
    assert -0.1 < drift < -0.025
    assert lateral_after_1s(5.0) - lateral_after_1s(0.0) == pytest.approx(-drift, rel=0.2)


@pytest.mark.parametrize("model", ["mb", "std"])
def test_standing_start_and_braking_to_rest(model):
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=0.0)
    for _ in range(50):
        plant.advance(Command(throttle=0.3), Environment(), 0.1)
    assert plant.true_measurement().vx_mps > 4.0
    for _ in range(60):
        plant.advance(Command(brake_mpa=1.0), Environment(), 0.1)
    assert abs(plant.true_measurement().vx_mps) < 0.15


def test_controllers_see_the_commonroad_car():
    view = controller_view(CAR)
    assert view.mass_kg == pytest.approx(1093.3, abs=0.1)  # BMW 320i, vehicle 2
    assert view.steer_rate_max_rad_s == pytest.approx(0.4)


@pytest.mark.parametrize("plant", ["commonroad-mb", "commonroad-std"])
def test_paper_lane_change_on_their_models(plant):
    # The whole run, both MPCs, and its figures: tests/golden.py. Here its first 2.5 s (the first
    # lane change), and what the controller is told.
    r = run("paper-lane-change", "e-mpc", overrides=[f"run.plant={plant}", "scenario.duration_s=2.5"])
    assert r.status == "ok" and r.metrics["qp_failures"] == 0
    # The controllers are designed on the CommonRoad car's data sheet, not on our sedan.
    assert r.config["nominal"]["mass_kg"] == pytest.approx(1093.3, abs=0.1)
    assert r.config["vehicle"]["mass_kg"] == 1575.0


@pytest.mark.parametrize("model", ["mb", "std"])
def test_full_braking_does_not_lock_their_wheels(model):
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=25.0)
    for _ in range(10):
        plant.advance(Command(brake_mpa=5.0), Environment(), 0.1)
    wheels = plant.x[23:27] if model == "mb" else plant.x[7:9]
    v = plant.true_measurement().vx_mps
    assert v > 5.0 and wheels.min() * float(plant.p.R_w) > 0.7 * v  # rolling, slip below ABS's release
    speeds = []
    for _ in range(60):  # the brake pressure decays with its 0.45 s lag, then the car drives away
        plant.advance(Command(throttle=0.5), Environment(), 0.1)
        speeds.append(plant.true_measurement().vx_mps)
    assert speeds[-1] > min(speeds) + 1.0


@pytest.mark.parametrize("model", ["mb", "std"])
def test_axle_forces_come_from_their_tyres_and_balance_the_turn(model):
    """In a steady turn the two axles' lateral forces (their tyre model at the state) carry the car's
    m a_y, and front and rear slip angles have the turn's sign."""
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=15.0)
    for _ in range(60):
        plant.advance(Command(throttle=0.07, steer_rad=0.03), Environment(), 0.1)
    m = plant.true_measurement()
    lateral_force = m.fy_front_n * math.cos(m.delta_rad) + m.fy_rear_n
    assert m.ay_mps2 > 2.0
    assert lateral_force == pytest.approx(plant.m * m.ay_mps2, rel=0.03)
    assert m.alpha_front_rad > 0.005 and m.alpha_rear_rad > 0.005
    # Their tyres' linear range: force over slip near the per-tyre stiffness F_z p_Ky1 of their data.
    static_rear = plant.m * 9.81 * plant.p.a / (plant.p.a + plant.p.b) / 2
    assert m.fy_rear_n / (2 * m.alpha_rear_rad) == pytest.approx(-static_rear * plant.p.tire.p_ky1, rel=0.3)


@pytest.mark.parametrize("model", ["mb", "std"])
def test_road_friction_scales_their_tyres(model):
    """Full steering lock at 20 m/s: the lateral acceleration saturates near mu g."""
    peaks = {}
    for mu in (1.0, 0.5):
        plant = CommonRoadPlant(CAR, model=model)
        plant.reset(speed_mps=20.0)
        ay = []
        for _ in range(25):
            plant.advance(Command(steer_rad=0.08), Environment(mu=mu), 0.1)
            ay.append(plant.true_measurement().ay_mps2)
        peaks[mu] = max(ay)
    assert peaks[1.0] > 8.0
    assert 0.4 * 9.81 < peaks[0.5] < 0.62 * 9.81


@pytest.mark.parametrize("model", ["mb", "std"])
def test_our_abs_releases_only_the_locked_wheels_share(model):
    """A wheel lifted in a hard turn locks: our ABS on their single brake input lets through the
    brake force of the wheels that still roll (their T_sb split), not nothing."""
    plant = CommonRoadPlant(CAR, model=model)
    plant.reset(speed_mps=20.0)
    x = plant.x.copy()
    assert plant._abs(x, 20.0) == pytest.approx(1.0)
    x[23 if model == "mb" else 7] = 0.0  # the (left) front wheel locked
    t_sb = float(plant.p.T_sb)
    expected = 1.0 - (0.5 * t_sb if model == "mb" else t_sb)
    assert plant._abs(x, 20.0) == pytest.approx(expected)


@pytest.mark.parametrize("vehicle", [1, 3])
def test_their_other_cars_drive_the_lane_change(vehicle):
    """Ford Escort and VW Vanagon: the controllers get each car's data sheet and the E-MPC holds it."""
    r = run("paper-lane-change", "e-mpc", overrides=["run.plant=commonroad-mb", f"plant.commonroad_vehicle={vehicle}"])
    assert r.status == "ok" and r.metrics["lateral_max_abs_m"] <= 0.10
    assert r.config["vehicle"]["mass_kg"] != pytest.approx(controller_view(CAR).mass_kg)
