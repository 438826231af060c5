"""The LPV bicycle model against its nonlinear origin and the matrix exponential."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from avctl.control.lpv_model import (
    LX,
    BicycleParams,
    continuous_matrices,
    discretise,
    expm_held,
    model_matrices,
    rate_limited_lag,
)

CAR = BicycleParams(mass_kg=1575.0, yaw_inertia_kgm2=2875.0, lf_m=1.2, lr_m=1.6)


def nonlinear_bicycle(x, delta, vx, cf, cr, car=CAR):
    """Eq. 7 (corrected) with linear tyres, without small-angle shortcuts in the kinematics."""
    vy, psi, r, y = x
    m, iz, lf, lr = car.mass_kg, car.yaw_inertia_kgm2, car.lf_m, car.lr_m
    alpha_f = delta - (vy + lf * r) / vx
    alpha_r = (lr * r - vy) / vx
    fyf, fyr = 2 * cf * alpha_f, 2 * cr * alpha_r
    return np.array([(fyf + fyr) / m - vx * r, r, (lf * fyf - lr * fyr) / iz, vx * np.sin(psi) + vy * np.cos(psi)])


@pytest.mark.parametrize("vx", [5.0, 15.0, 30.0])
def test_matrices_are_the_jacobian_of_the_bicycle_model(vx):
    cf, cr = 80000.0, 70000.0
    a, b, _ = continuous_matrices(vx, cf, cr, CAR.mass_kg, CAR.yaw_inertia_kgm2, CAR.lf_m, CAR.lr_m)
    x0, h = np.zeros(4), 1e-6
    jac = np.column_stack(
        [
            (nonlinear_bicycle(x0 + h * ei, 0.0, vx, cf, cr) - nonlinear_bicycle(x0 - h * ei, 0.0, vx, cf, cr))
            / (2 * h)
            for ei in np.eye(4)
        ]
    )
    np.testing.assert_allclose(a, jac, rtol=1e-6, atol=1e-8)
    jb = (nonlinear_bicycle(x0, h, vx, cf, cr) - nonlinear_bicycle(x0, -h, vx, cf, cr)) / (2 * h)
    np.testing.assert_allclose(b[:, 0], jb, rtol=1e-6)
    # PAPER.md's corrections: a13 carries its factor 2; row 2 is psi_dot = r.
    assert a[LX.VY, LX.R] == pytest.approx(-vx - 2 * (CAR.lf_m * cf - CAR.lr_m * cr) / (CAR.mass_kg * vx))
    assert list(a[LX.PSI]) == [0.0, 0.0, 1.0, 0.0]


def test_zoh_is_the_exponential_of_the_augmented_matrix():
    a, b, e = continuous_matrices(12.0, 80000.0, 70000.0, CAR.mass_kg, CAR.yaw_inertia_kgm2, CAR.lf_m, CAR.lr_m)
    ad, bd, ed = discretise(a, b, e, 0.1, True)
    m = np.zeros((6, 6))
    m[:4, :4], m[:4, 4:5], m[:4, 5:6] = a, b, e
    ref = expm(0.1 * m)
    np.testing.assert_allclose(ad, ref[:4, :4], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(bd, ref[:4, 4:5], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ed, ref[:4, 5:6], rtol=1e-12, atol=1e-14)


def test_expm_held_matches_scipy_on_stiff_matrices():
    rng = np.random.default_rng(1)
    for scale in (0.01, 1.0, 30.0):
        a, w = rng.normal(size=(6, 6)) * scale, rng.normal(size=(6, 3)) * scale
        m = np.zeros((9, 9))
        m[:6, :6], m[:6, 6:] = a, w
        ref = expm(m)
        phi, gam = expm_held(a, w)
        np.testing.assert_allclose(phi, ref[:6, :6], rtol=1e-10, atol=1e-12 * np.abs(ref).max())
        np.testing.assert_allclose(gam, ref[:6, 6:], rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def test_euler_is_unstable_at_low_speed_while_zoh_is_not():
    ts = 0.1
    a, b, e = continuous_matrices(3.0, 80000.0, 70000.0, CAR.mass_kg, CAR.yaw_inertia_kgm2, CAR.lf_m, CAR.lr_m)
    # The continuous model's lateral modes are stable (the psi and y integrators sit at 0).
    assert np.max(np.linalg.eigvals(a).real) < 1e-9
    rho_euler = np.max(np.abs(np.linalg.eigvals(discretise(a, b, e, ts, False)[0])))
    rho_zoh = np.max(np.abs(np.linalg.eigvals(discretise(a, b, e, ts, True)[0])))
    assert rho_euler > 1.5
    assert rho_zoh <= 1.0 + 1e-9


def test_augmented_form_applies_u_prev_plus_increment():
    a5, b5, e5, c5 = model_matrices(15.0, 80000.0, 70000.0, CAR, 0.1)
    a, b, e = continuous_matrices(15.0, 80000.0, 70000.0, CAR.mass_kg, CAR.yaw_inertia_kgm2, CAR.lf_m, CAR.lr_m)
    ad, bd, ed = discretise(a, b, e, 0.1, True)
    x, u_prev, du, w = np.array([0.1, 0.02, -0.03, 0.5]), 0.01, 0.004, 0.2
    xi_next = a5 @ np.append(x, u_prev) + b5[:, 0] * du + e5[:, 0] * w
    np.testing.assert_allclose(xi_next[:4], ad @ x + bd[:, 0] * (u_prev + du) + ed[:, 0] * w)
    assert xi_next[4] == pytest.approx(u_prev + du)
    np.testing.assert_allclose(c5 @ np.append(x, u_prev), [x[LX.Y], x[LX.PSI]])


@pytest.mark.parametrize(("tau", "rate", "ts"), [(0.05, 0.4, 0.1), (0.05, 1.0, 0.1), (0.02, 0.5, 0.05)])
def test_rate_limited_lag_is_the_lag_behind_a_full_step_staircase(tau, rate, ts):
    """Integrate the actuator, delta_dot = clip((u - delta) / tau, +-rate), under a staircase of
    full-size steps (rate x ts each). A first-order model with lag L follows the staircase, whose
    mean is the ramp rate (t + ts / 2), at rate (t + ts / 2 - L): the wheel angle at the end of each
    step must settle there."""
    step, dt = rate * ts, 1e-5
    delta, t, lags = 0.0, 0.0, []
    for k in range(60):
        u = (k + 1) * step
        for _ in range(round(ts / dt)):
            delta += dt * min(max((u - delta) / tau, -rate), rate)
            t += dt
        if k > 40:  # settled; t = (k + 1) ts here
            lags.append(((k + 1.5) * step - delta) / rate)
    assert np.mean(lags) == pytest.approx(rate_limited_lag(tau, rate, step, ts), rel=0.03)
    assert np.mean(lags) > tau + 0.4 * ts  # well above the unsaturated lag alone
