"""The pose filter: its steady-state gain, its odometry, and what it does to noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.control.pose_filter import PoseFilter, steady_state_gain
from avctl.sim.loop import run
from avctl.vehicle.plant import Measurement, PlantSettings


def reading(t, x, y, psi, vx=15.0, vy=0.0, r=0.0):
    return Measurement(
        t=t, x_m=x, y_m=y, psi_rad=psi, vx_mps=vx, vy_mps=vy, r_rad_s=r, ax_mps2=0.0, ay_mps2=0.0,
        delta_rad=0.0, fy_front_n=0.0, fy_rear_n=0.0, alpha_front_rad=0.0, alpha_rear_rad=0.0,
        motor_torque_nm=0.0, battery_current_a=0.0,
    )  # fmt: skip


@pytest.mark.parametrize(("q", "r"), [(1e-6, 4e-4), (1e-2, 1e-2), (1.0, 1e-4)])
def test_steady_state_gain_is_the_riccati_recursions_limit(q, r):
    p = 1.0
    for _ in range(5000):
        p_prior = p + q
        k = p_prior / (p_prior + r)
        p = (1 - k) * p_prior
    assert steady_state_gain(q, r) == pytest.approx(k, rel=1e-9)
    assert steady_state_gain(q, 0.0) == 1.0  # a perfect sensor is taken as it is


def circle(t, v=15.0, r=0.3):
    """A car on a circle of radius v / r, from the origin heading along x."""
    psi = r * t
    return (v / r) * math.sin(psi), (v / r) * (1 - math.cos(psi)), psi


def test_noise_free_sensors_pass_through_and_dropouts_are_bridged_by_odometry():
    f = PoseFilter.from_sensors(0.1, PlantSettings(noise=False))
    for k in range(10):
        x, y, psi = circle(0.1 * k)
        pose, fault = f.update(reading(0.1 * k, x, y, psi, r=0.3))
        assert pose == (x, y, psi) and not fault
    for k in range(10, 20):  # one second without the pose: odometry along the arc
        pose, fault = f.update(reading(0.1 * k, math.nan, math.nan, math.nan, r=0.3))
        assert fault
    x, y, psi = circle(1.9)
    assert math.hypot(pose[0] - x, pose[1] - y) < 0.01 and abs(pose[2] - psi) < 1e-9
    assert f.update(reading(2.0, 1.0, 2.0, math.nan, vx=math.nan))[0] is None  # nothing to go by


def test_a_gap_in_every_sensor_is_predicted_over_its_whole_length():
    # Noisy sensors (gain < 1) keep the prediction in the estimate; after 0.5 s with no usable
    # reading at all, the first good one is predicted over the 0.6 s since the last.
    f = PoseFilter.from_sensors(0.1, PlantSettings(noise=True))
    for k in range(10):
        f.update(reading(0.1 * k, 15.0 * 0.1 * k, 0.0, 0.0))
    for k in range(10, 15):
        assert f.update(reading(0.1 * k, math.nan, math.nan, math.nan, vx=math.nan))[0] is None
    pose, fault = f.update(reading(1.5, math.nan, math.nan, math.nan))  # pose still out: odometry
    assert fault and pose[0] == pytest.approx(15.0 * 1.5, abs=1e-9) and pose[1] == 0.0


def test_noisy_pose_is_smoothed_by_the_sensors_gain():
    settings = PlantSettings(noise=True)
    f = PoseFilter.from_sensors(0.1, settings)
    rng = np.random.default_rng(1)
    errors, raw = [], []
    for k in range(600):
        x, y, psi = circle(0.1 * k)
        nx, ny = rng.normal(0.0, settings.noise_position_m, 2)
        pose, _ = f.update(reading(0.1 * k, x + nx, y + ny, psi + rng.normal(0.0, settings.noise_yaw_rad), r=0.3))
        if k > 100:
            errors.append(math.hypot(pose[0] - x, pose[1] - y))
            raw.append(math.hypot(nx, ny))
    assert np.sqrt(np.mean(np.square(errors))) < np.sqrt(np.mean(np.square(raw))) / 2.5


@pytest.mark.parametrize("plant", ["avctl", "commonroad-mb"])
def test_noisy_sensors_lane_change(plant):
    """2 cm position and 2 mrad yaw noise: without the filter the E-MPC loses the multibody car."""
    if plant != "avctl":
        pytest.importorskip("vehiclemodels")
    r = run("paper-lane-change", "e-mpc", overrides=[f"run.plant={plant}", "plant.noise=true"])
    assert r.status == "ok" and r.metrics["lateral_max_abs_m"] <= 0.05
