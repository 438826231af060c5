"""Eq. 12 and the acceleration passes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.control.speed_planner import PlannerSettings, SpeedPlanner, curvature_speed_limit, limit_accelerations
from avctl.road.library import load_scenario
from avctl.road.scenario import ScenarioOptions
from avctl.vehicle.params import GRAVITY_MPS2 as G


@pytest.mark.parametrize("mu", [0.3, 0.95])
def test_flat_circle_limit_is_sqrt_mu_g_r(mu):
    sc = load_scenario("circle", ScenarioOptions(radius_m=40.0, speed_kph=200.0, mu=mu))
    planner = SpeedPlanner(sc, PlannerSettings(friction_utilisation=1.0))  # eq. 12 itself
    mid = sc.path.length_m / 2
    assert planner.limit(mid) == pytest.approx(math.sqrt(mu * G * 40.0), rel=0.01)
    assert planner.speed(0.0, mid) == pytest.approx(math.sqrt(mu * G * 40.0), rel=0.01)
    # The default plans at 80 % of the friction.
    assert SpeedPlanner(sc).limit(mid) == pytest.approx(math.sqrt(0.8 * mu * G * 40.0), rel=0.01)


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
