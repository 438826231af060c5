"""Eq. 12 and the acceleration passes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.control.speed_planner import PlannerSettings, SpeedPlanner, curvature_speed_limit, limit_accelerations
from avctl.road.library import load_scenario
from avctl.road.scenario import ScenarioOptions
from avctl.vehicle.params import GRAVITY_MPS2 as G

NO_LATERAL_CAP = PlannerSettings(friction_utilisation=1.0, lateral_accel_max_mps2=100.0)


@pytest.mark.parametrize("mu", [0.3, 0.95])
def test_flat_circle_limit_is_sqrt_mu_g_r_with_the_assumed_mu(mu):
    # The road's own mu (0.5 here) is the plant's truth: the planner plans with the mu it assumes.
    sc = load_scenario("circle", ScenarioOptions(radius_m=40.0, speed_kph=200.0, mu=0.5))
    planner = SpeedPlanner(sc, NO_LATERAL_CAP, mu=mu)  # eq. 12 itself
    mid = sc.path.length_m / 2
    assert planner.limit(mid) == pytest.approx(math.sqrt(mu * G * 40.0), rel=0.01)
    assert planner.speed(0.0, mid) == pytest.approx(math.sqrt(mu * G * 40.0), rel=0.01)
    # The default plans at 75 % of the assumed friction, 1 by default.
    assert SpeedPlanner(sc).limit(mid) == pytest.approx(math.sqrt(0.75 * G * 40.0), rel=0.01)


def test_lateral_acceleration_cap():
    sc = load_scenario("circle", ScenarioOptions(radius_m=40.0, speed_kph=200.0))
    planner = SpeedPlanner(sc, PlannerSettings(lateral_accel_max_mps2=4.0))
    assert planner.limit(sc.path.length_m / 2) == pytest.approx(math.sqrt(4.0 * 40.0), rel=0.01)


def _steering(bound=0.5, ku=0.0, rate=1.0):
    from avctl.control.speed_planner import SteeringDemand

    return SteeringDemand(2.8, ku, lambda v: bound, rate)


def test_steering_cap_keeps_the_steady_state_steering_within_its_share_of_the_bound():
    # Radius 10 m: kinematic steering atan(0.28) = 0.273 rad; with understeer K = 0.005 rad/(m/s^2)
    # the steering 0.273 + K v^2 / 10 reaches 0.85 * 0.35 = 0.2975 rad at v^2 = 0.0245 * 10 / 0.005,
    # v = 7.0 m/s.
    sc = load_scenario("circle", ScenarioOptions(radius_m=10.0, speed_kph=100.0))
    planner = SpeedPlanner(sc, NO_LATERAL_CAP, steering=_steering(bound=0.35, ku=0.005, rate=100.0))
    expected = math.sqrt((0.85 * 0.35 - math.atan(0.28)) * 10.0 / 0.005)
    assert planner.limit(sc.path.length_m / 2) == pytest.approx(expected, abs=0.21)  # the 0.2 m/s grid
    # A radius the car cannot steer at any speed: the planner's floor, and the path says where.
    tight = load_scenario("circle", ScenarioOptions(radius_m=5.0, speed_kph=100.0))
    floor = SpeedPlanner(tight, NO_LATERAL_CAP, steering=_steering(bound=0.3))
    assert floor.limit(tight.path.length_m / 2) == pytest.approx(PlannerSettings().min_speed_mps)
    # The path knows where it is tighter than a turning radius: all of this circle for a 6 m one,
    # none of it for the sedan's 4.1 m (2.8 m / tan(0.6 rad)).
    assert tight.path.tighter_than(2.8 / math.tan(0.6)) == []
    ((s0, s1, r_min),) = tight.path.tighter_than(6.0)
    assert s0 < 1.0 and s1 > tight.path.length_m - 1.0 and r_min == pytest.approx(5.0, rel=0.02)


def test_steering_rate_cap_on_a_curvature_ramp():
    # A clothoid whose curvature grows by 0.02 1/m per metre: following it at v takes
    # d delta/dt ~ L v dkappa/ds = 0.056 v rad/s; the cap 0.7 * 0.2 rad/s allows v = 2.5 m/s.
    from avctl.road.path import from_curvature
    from avctl.road.profile import Profile
    from avctl.road.scenario import Scenario

    path = from_curvature([(20.0, 0.0, 0.0), (5.0, 0.0, 0.1), (20.0, 0.1, 0.1)])
    sc = Scenario("ramp", "", path, Profile.constant(20.0, "speed"), "s", 30.0)
    planner = SpeedPlanner(sc, NO_LATERAL_CAP, steering=_steering(bound=1.0, rate=0.2))
    s_mid = 22.5
    v = planner.limit(s_mid)
    assert 2.0 < v < 2.8
    rate = 2.8 / (1 + (2.8 * 0.05) ** 2) * 0.02 * v
    assert rate <= 0.7 * 0.2 + 0.02


def test_banked_curve_follows_eq_12():
    kappa, mu, phi = 1 / 60.0, 0.8, math.radians(6.0)
    expected = math.sqrt(G / kappa * (math.tan(phi) + mu) / (1 - mu * math.tan(phi)))
    assert float(curvature_speed_limit(np.array([kappa]), mu, phi)[0]) == pytest.approx(expected)
    # A right turn on the same road is hurt by the bank.
    expected_right = math.sqrt(G / kappa * (-math.tan(phi) + mu) / (1 + mu * math.tan(phi)))
    assert float(curvature_speed_limit(np.array([-kappa]), mu, phi)[0]) == pytest.approx(expected_right)


def test_passes_respect_acceleration_limits():
    rng = np.random.default_rng(0)
    s = np.linspace(0, 500, 1001)
    v = rng.uniform(5, 40, s.size)
    out = limit_accelerations(s, v, accel=2.0, decel=3.0)
    dv2 = np.diff(out**2) / (2 * np.diff(s))
    assert np.all(dv2 <= 2.0 + 1e-9) and np.all(dv2 >= -3.0 - 1e-9)
    assert np.all(out <= v + 1e-12)


def test_straight_road_leaves_the_reference_alone():
    sc = load_scenario("straight")
    planner = SpeedPlanner(sc)
    for t in (0.0, 10.0, 20.0, 30.0):
        assert planner.speed(t, 100.0) == sc.reference_speed(t, 100.0)


def test_planner_slows_before_a_bend_and_can_be_disabled():
    sc = load_scenario("iso3888-2", ScenarioOptions(speed_kph=120.0))
    planner = SpeedPlanner(sc, PlannerSettings(decel_max_mps2=3.0))
    s_bend = float(sc.path.s[np.argmax(np.abs(sc.path.curvature))])
    assert planner.limit(s_bend - 20.0) < 120 / 3.6
    assert SpeedPlanner(sc, PlannerSettings(enabled=False)).speed(0.0, s_bend) == pytest.approx(120 / 3.6)


def test_friction_circle_limits_acceleration_in_bends():
    # On a constant-radius bend near the cap, the forward pass may not also ask for full acceleration.
    s = np.linspace(0.0, 200.0, 401)
    kappa = np.full(s.size, 1 / 50.0)
    grip = np.full(s.size, 0.8 * G)
    v0 = np.full(s.size, 40.0)
    v0[0] = 5.0
    free = limit_accelerations(s, v0, accel=3.0, decel=3.0)
    circle = limit_accelerations(s, v0, accel=3.0, decel=3.0, kappa=kappa, grip=grip)
    assert np.all(circle <= free + 1e-12)
    ax = np.diff(circle**2) / (2 * np.diff(s))
    ay = circle[:-1] ** 2 * kappa[:-1]
    room = np.sqrt(np.maximum(grip[0] ** 2 - ay**2, 0.0))
    assert np.all(ax <= np.maximum(room, 0.2) + 1e-9)  # inside the circle (or at the 0.2 m/s^2 floor)
    assert np.max(ax) > 2.9 and ax[-1] < 1.0  # full acceleration while slow, little near the cap


def test_the_passes_keep_inside_the_driven_and_the_braked_axles_circle():
    """With ``grip_share`` (s_drive, s_brake), each pass's acceleration in the bend is the point
    mass circle's over the share, exactly: ``a_x = sqrt(grip^2 - (v^2 kappa)^2) / s``, so that the
    axle carrying the traction (front-driven: all of it on 58 % of the weight) or the braking
    stays inside its own circle. The nominal car's shares are the joint MPC's."""
    from avctl.vehicle.params import axle_grip_share, load_vehicle

    s = np.linspace(0.0, 100.0, 201)
    kappa = np.full(s.size, 1 / 50.0)
    grip = np.full(s.size, 0.6 * G)
    share = axle_grip_share(load_vehicle())
    assert share[0] == pytest.approx(load_vehicle().wheelbase_m / load_vehicle().cg_to_rear_axle_m)  # front-driven
    up = np.full(s.size, 30.0)
    up[0] = 5.0
    narrow = limit_accelerations(s, up, accel=9.0, decel=9.0, kappa=kappa, grip=grip, grip_share=share)
    ax = np.diff(narrow**2) / (2 * np.diff(s))
    room = np.sqrt(np.maximum(grip[0] ** 2 - (narrow[:-1] ** 2 * kappa[:-1]) ** 2, 0.0))
    moving = room / share[0] > 0.2  # above the passes' floor
    assert np.allclose(ax[moving], room[moving] / share[0], rtol=1e-9)
    down = np.full(s.size, 30.0)
    down[-1] = 5.0
    braked = limit_accelerations(s, down, accel=9.0, decel=9.0, kappa=kappa, grip=grip, grip_share=share)
    dx = -np.diff(braked**2) / (2 * np.diff(s))
    room = np.sqrt(np.maximum(grip[0] ** 2 - (braked[1:] ** 2 * kappa[1:]) ** 2, 0.0))
    slowing = (room / share[1] > 0.2) & (braked[1:] < 30.0 - 1e-9)
    assert slowing.sum() > 10 and np.allclose(dx[slowing], room[slowing] / share[1], rtol=1e-9)


def test_a_car_starting_faster_than_its_reference_slows_at_the_planned_deceleration():
    """20 m/s on a straight road whose reference is 10 m/s: v(s) = sqrt(v0^2 - 2 d s) until it
    meets the reference, d = decel_max (2 m/s^2): 75 m to get there."""
    from avctl.road.path import from_curvature
    from avctl.road.profile import Profile
    from avctl.road.scenario import Scenario

    path = from_curvature([(300.0, 0.0, 0.0)])
    sc = Scenario("fast start", "", path, Profile.constant(10.0, "speed"), "s", 30.0, initial_speed_mps=20.0)
    planner = SpeedPlanner(sc, PlannerSettings(decel_max_mps2=2.0))
    for s in (0.0, 20.0, 50.0):
        assert planner.speed(0.0, s) == pytest.approx(math.sqrt(400.0 - 4.0 * s), rel=1e-3)
    assert planner.speed(0.0, 80.0) == pytest.approx(10.0)


def test_understeer_gradient_has_its_closed_form():
    from avctl.control.stability import understeer_gradient

    # K = m / L (l_r / 2 c_f - l_f / 2 c_r) = 1575 / 2.8 (1.6 / 160000 - 1.2 / 140000) rad / (m/s^2)
    assert understeer_gradient(1575.0, 1.2, 1.6, 80000.0, 70000.0) == pytest.approx(8.0357e-4, rel=1e-4)
    # An oversteering car (rear tyres much softer): negative.
    assert understeer_gradient(1575.0, 1.2, 1.6, 80000.0, 30000.0) < 0


def test_a_fast_start_ahead_of_the_paths_beginning_is_not_capped_to_the_reference():
    """The car starts 3 m along the path (a CommonRoad path begins behind the car): the slowing
    is from the car's own speed there, not carried up from the slower reference behind it."""
    from avctl.road.path import from_curvature
    from avctl.road.profile import Profile
    from avctl.road.scenario import Scenario, StartState

    path = from_curvature([(300.0, 0.0, 0.0)])
    start = StartState(3.0, 0.0, 0.0, 20.0)
    ref = Profile.constant(10.0, "speed")
    sc = Scenario("fast start", "", path, ref, "s", 30.0, initial_speed_mps=20.0, start=start)
    planner = SpeedPlanner(sc, PlannerSettings(decel_max_mps2=2.0))
    for s in (3.0, 23.0, 53.0):
        assert planner.speed(0.0, s) == pytest.approx(math.sqrt(400.0 - 4.0 * (s - 3.0)), rel=1e-3)


def test_the_cap_to_arrive_on_time_is_exact_over_the_planned_profile():
    """A straight 100 m at 10 m/s, then 100 m below a 5 m/s limit: the uncapped plan takes
    30 s. To take 40 s the cap c solves 100 / c + 20 = 40 (c = 5, the second part unchanged);
    to take 60 s, 200 / c = 60; a goal later than the plan needs no cap."""
    from avctl.road.path import from_curvature
    from avctl.road.profile import Profile
    from avctl.road.scenario import Scenario

    path = from_curvature([(200.0, 0.0, 0.0)])
    ref = Profile(np.array([0.0, 100.0, 100.01, 200.0]), np.array([10.0, 10.0, 5.0, 5.0]), "speed")
    sc = Scenario("two limits", "", path, ref, "s", 60.0, initial_speed_mps=10.0)
    planner = SpeedPlanner(sc, PlannerSettings(decel_max_mps2=100.0, accel_max_mps2=100.0))
    assert planner.cap_to_arrive(0.0, 200.0, 25.0) == math.inf
    assert planner.cap_to_arrive(0.0, 200.0, 35.0) == pytest.approx(100.0 / 15.0, rel=0.01)
    assert planner.cap_to_arrive(0.0, 200.0, 60.0) == pytest.approx(200.0 / 60.0, rel=0.01)


def test_the_planners_scalar_lookup_is_numpys_interp():
    planner = SpeedPlanner(load_scenario("paper-general"))
    rng = np.random.default_rng(2)
    for s in np.concatenate([[-3.0, 0.0, planner.s[-1], planner.s[-1] + 5.0], rng.uniform(0, planner.s[-1], 200)]):
        assert planner.limit(float(s)) == pytest.approx(np.interp(s, planner.s, planner.v_limit), rel=1e-12, abs=1e-12)


def test_the_loops_planner_plans_on_the_nominal_cars_axle_circles():
    from avctl.control.factory import nominal_planner
    from avctl.settings.run import load_run_config
    from avctl.vehicle.params import axle_grip_share

    cfg = load_run_config(None, [], "paper-general")
    car = cfg.nominal.vehicle  # the paper's sedan: front-driven
    planner = nominal_planner(load_scenario("paper-general"), cfg)
    assert planner.grip_share == axle_grip_share(car)
    assert planner.grip_share[0] == pytest.approx(car.wheelbase_m / car.cg_to_rear_axle_m)
    # The sampling planner's caps stay on the point mass's circle: its candidates check their own
    # accelerations against it (planning.friction_share).
    from avctl.control.factory import _road_speeds

    road, wide = _road_speeds(load_scenario("paper-general"), cfg)
    point = nominal_planner(load_scenario("paper-general"), cfg, rate_capped=False, axle_circles=False)
    assert point.grip_share == (1.0, 1.0)
    np.testing.assert_array_equal(road.road_mps, point.v_corner)
    axles = nominal_planner(load_scenario("paper-general"), cfg, rate_capped=False)
    assert np.all(axles.v_road <= point.v_road + 1e-9) and np.any(axles.v_road < point.v_road - 0.1)
