"""The recorded traffic's futures: interpolated on the recording, on at constant velocity beyond
it, absent before it; the horizon read by columns is the per-user reading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.planning.prediction import RecordedFutures
from avctl.road.traffic import RoadUser, Traffic


def _traffic() -> Traffic:
    t = np.arange(1.0, 3.0 + 1e-9, 0.1)
    heading = math.radians(30.0)
    s = 5.0 * (t - 1.0)
    driving = RoadUser(1, "car", 4.5, 1.8, t, s * math.cos(heading), s * math.sin(heading), np.full(t.size, heading),
                       np.full(t.size, 5.0))  # fmt: skip
    parked = RoadUser(2, "parkedVehicle", 4.5, 1.8, np.array([0.0]), np.array([7.0]), np.array([-3.0]),
                      np.array([0.4]), np.array([0.0]))  # fmt: skip
    braking_t = np.arange(0.0, 2.0 + 1e-9, 0.1)
    braking = RoadUser(3, "car", 4.5, 1.8, braking_t, 10.0 * braking_t - braking_t**2, np.zeros(braking_t.size),
                       np.zeros(braking_t.size), 10.0 - 2.0 * braking_t)  # fmt: skip
    return Traffic((driving, parked, braking))


@pytest.mark.parametrize("t0", [0.0, 0.05, 0.5, 1.0, 2.73, 4.0])
def test_the_futures_are_the_recordings_held_at_constant_velocity_beyond_them(t0):
    fut = RecordedFutures(_traffic()).over(t0, 31, 0.1)
    t = t0 + 0.1 * np.arange(31)
    # The car driving 5 m/s at 30 deg from t = 1 s to 3 s: absent before, on at 5 m/s after.
    s = 5.0 * (t - 1.0)
    expect_x = np.where(t < 1.0 - 1e-9, np.nan, s * math.cos(math.radians(30.0)))
    np.testing.assert_allclose(fut.x_m[0], expect_x, atol=1e-9)
    np.testing.assert_allclose(fut.y_m[0][t >= 1.0], (s * math.sin(math.radians(30.0)))[t >= 1.0], atol=1e-9)
    # The parked car where it stands, at all times; the braking car on at its last speed (6 m/s).
    assert np.all(fut.x_m[1] == 7.0) and np.all(fut.v_mps[1] == 0.0) and fut.static.tolist() == [False, True, False]
    inside = t <= 2.0
    np.testing.assert_allclose(fut.x_m[2][~inside], 16.0 + 6.0 * (t[~inside] - 2.0), atol=1e-9)
    np.testing.assert_allclose(fut.v_mps[2][~inside], 6.0, atol=1e-12)
    # Linear interpolation between the 0.1 s states (of a quadratic: within its curvature's error).
    np.testing.assert_allclose(fut.x_m[2][inside], 10.0 * t[inside] - t[inside] ** 2, atol=0.0026)


def test_the_horizon_read_by_columns_is_each_users_own_reading():
    pred = RecordedFutures(_traffic())
    for t0 in np.linspace(-0.5, 4.5, 23):
        fut = pred.over(float(t0), 41, 0.1)
        rows = np.arange(3)
        t = np.broadcast_to(t0 + 0.1 * np.arange(41), (3, 41))
        for got, want in zip((fut.x_m, fut.y_m, fut.psi_rad, fut.v_mps), pred.sample(rows, t), strict=True):
            np.testing.assert_array_equal(got, want)
