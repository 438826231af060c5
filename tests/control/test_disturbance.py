"""The disturbance estimate: offset-free tracking against a steady push the model does not know."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.control.disturbance import LATERAL_ACCEL_MAX_MPS2, DisturbanceObserver
from avctl.control.lpv_model import LX, BicycleParams
from avctl.control.mpc import LateralMPC, MPCSettings

CAR = BicycleParams(mass_kg=1575.0, yaw_inertia_kgm2=2875.0, lf_m=1.2, lr_m=1.6)
CF, CR = 80000.0, 70000.0
VX = 20.0


def drive(push, observe: bool, seconds: float = 6.0):
    """The MPC on its own linear model pushed by a held ``[a_y, r_dot]``; the last state and estimate."""
    s = MPCSettings(steering_lag_s=0.05, disturbance_time_constant_s=0.2 if observe else 0.0)
    mpc = LateralMPC(CAR, s)
    obs = DisturbanceObserver(0.2, s.sample_time_s) if observe else None
    a, b, _, _, g = mpc.scheduled(VX, CF, CR)
    xi = np.zeros(6)
    r_ref = np.zeros(s.horizon)
    for _ in range(int(seconds / s.sample_time_s)):
        d = None if obs is None else obs.update(xi[:5], xi[5], VX)
        step = mpc.step(xi[:5], xi[5], VX, CF, CR, r_ref, disturbance=d)
        if obs is not None:
            obs.predicted(step.next_free, step.next_move, step.disturbance_input, xi[5])
        xi = a @ xi + b[:, 0] * (step.steer_rad - xi[5]) + g @ np.asarray(push)
    return xi, None if obs is None else obs.d


def test_the_estimate_finds_a_steady_push_and_the_car_holds_the_path():
    push = (0.6, -0.15)
    xi, d = drive(push, observe=True)
    np.testing.assert_allclose(d, push, atol=1e-4)
    assert abs(xi[LX.Y]) < 1e-4
    # Without it the same push holds the car off the path.
    xi_plain, _ = drive(push, observe=False)
    assert abs(xi_plain[LX.Y]) > 20 * abs(xi[LX.Y]) + 1e-3


def test_the_estimate_is_bounded_and_decays_when_it_cannot_be_trusted():
    obs = DisturbanceObserver(0.2, 0.1)
    g = np.zeros((6, 2))
    g[LX.VY, 0], g[LX.R, 1] = 0.1, 0.1
    obs.predicted(np.zeros(6), np.zeros(6), g, 0.0)
    x = np.zeros(5)
    x[LX.VY] = 5.0  # a huge miss: the tyres at their limit, not a push
    d = obs.update(x, 0.0, VX)
    assert d[0] == pytest.approx(LATERAL_ACCEL_MAX_MPS2)
    before = d.copy()
    slow = obs.update(np.zeros(5), 0.0, 0.5)  # below the speed where the model means much
    np.testing.assert_allclose(slow, before * np.exp(-0.1 / 0.2))
    obs.reset()
    assert not obs.d.any()
