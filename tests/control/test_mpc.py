"""The LPV-MPC's QP against known answers, limits and the slack's meaning."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from avctl.control.lpv_model import (
    LX,
    BicycleParams,
    continuous_matrices,
    model_and_disturbance,
    model_matrices,
    with_steering_lag,
)
from avctl.control.mpc import LateralMPC, MPCSettings, riccati_cost_to_go, steady_cornering
from avctl.control.stability import kinematic_sideslip_rad, sideslip_bound_rad, sideslip_steering_bound_rad

CAR = BicycleParams(mass_kg=1575.0, yaw_inertia_kgm2=2875.0, lf_m=1.2, lr_m=1.6)
CF, CR = 80000.0, 70000.0


def loose(**kw):
    """Settings whose constraints never bind, for the unconstrained answers."""
    return MPCSettings(
        steer_max_rad=10.0,
        steer_step_max_rad=10.0,
        sideslip_steer_bound=False,
        lateral_error_max_m=1e6,
        sideslip_state_bound=False,
        **kw,
    )


def disturbance_step(settings, vx, dist):
    """The state's change over a sample under a held ``[a_y, r_dot]``, by scipy's matrix exponential."""
    a, b, e = continuous_matrices(vx, CF, CR, CAR.mass_kg, CAR.yaw_inertia_kgm2, CAR.lf_m, CAR.lr_m)
    if settings.steering_lag_s:
        a, b, e = with_steering_lag(a, b, e, settings.steering_lag_s)
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[LX.VY, n], m[LX.R, n] = dist
    return np.append(scipy.linalg.expm(m * settings.sample_time_s)[:n, n], 0.0)


def brute_force_prediction(settings, x, u_prev, vx, r_ref, du, dist=(0.0, 0.0)):
    """Outputs [e_y, e_psi, r, v_y + v_x e_psi] at stages 1..Np, and the last augmented state, by
    simulation (under a held disturbance ``dist``)."""
    a, b, e, c = model_matrices(vx, CF, CR, CAR, settings.sample_time_s, steering_lag_s=settings.steering_lag_s)
    g = disturbance_step(settings, vx, dist)
    xi, ys = np.append(x, u_prev), []
    for j in range(settings.horizon):
        d = du[j] if j < settings.control_horizon else 0.0
        xi = a @ xi + b[:, 0] * d + e[:, 0] * r_ref[j] + g
        ys.append([*(c @ xi), xi[LX.R], xi[LX.VY] + vx * xi[LX.PSI]])
    return np.array(ys), xi


@pytest.mark.parametrize("dist", [(0.0, 0.0), (0.4, -0.2)])
@pytest.mark.parametrize("lag", [0.0, 0.05])
@pytest.mark.parametrize("terminal", [False, True])
@pytest.mark.parametrize("cost", ["standard", "enhanced"])
def test_unconstrained_solution_is_the_least_squares_one(cost, terminal, lag, dist):
    """Against least squares on a brute-force simulation; ``lag`` 0.05 s is the default model
    (five states: the road-wheel angle lags the command); ``dist`` a held lateral and yaw
    acceleration the MPC is told (offset-free MPC)."""
    s = loose(
        cost=cost, terminal_cost=terminal, q_yaw_rate=2.0, heading_weight_speed_mps=5.0, q_cross_track_rate=1.5,
        steering_lag_s=lag,
    )  # fmt: skip
    mpc = LateralMPC(CAR, s)
    x = np.array([0.05, 0.02, 0.01, 0.3] + ([0.004] if lag else []))
    u_prev, vx = 0.01, 15.0
    r_ref = np.full(s.horizon, 0.05)
    step = mpc.step(x, u_prev, vx, CF, CR, r_ref, disturbance=np.array(dist))
    assert step.status.ok and not step.fallback
    # Closed form: minimise sum_j w_j ||Y_j - Yr_j||_Q^2 + sum_i w_i R du_i^2 (+ the terminal cost,
    # from scipy's Riccati solution) with Y = Y_free + Gamma dU, Gamma built column by column from the
    # brute-force simulation; Q = (35, 3.25 (1 + (15/5)^2), 2, 1.5) on (e_y, e_psi, r - r_ref, de_y/dt).
    n_c = s.control_horizon
    y_free, xi_free = brute_force_prediction(s, x, u_prev, vx, r_ref, np.zeros(n_c), dist)
    runs = [brute_force_prediction(s, x, u_prev, vx, r_ref, np.eye(n_c)[i], dist) for i in range(n_c)]
    gamma = np.stack([y - y_free for y, _ in runs], axis=-1)
    theta_n = np.stack([xi - xi_free for _, xi in runs], axis=-1)
    j = np.arange(1, s.horizon + 1)
    w = s.beta**-j if cost == "enhanced" else np.ones(s.horizon)
    wu = np.full(n_c, 1 / s.beta) if cost == "enhanced" else np.ones(n_c)  # input_decay off
    q = np.array([35.0, 3.25 * 10.0, 2.0, 1.5])
    sq = np.sqrt(np.concatenate([w * qi for qi in q]))
    zero = np.zeros(s.horizon)
    # The heading's reference at each stage is the steady state's on the path under the path's
    # turning and the push (a side-slipping car's heading error), from scipy's exponential.
    a, b, e, _ = model_matrices(vx, CF, CR, CAR, s.sample_time_s, steering_lag_s=lag)
    target = steady_cornering(a, e[:, 0] * 0.05 + disturbance_step(s, vx, dist))
    y_err = y_free - np.column_stack([zero, np.full(s.horizon, target[LX.PSI]), r_ref, zero])
    blocks = [sq[:, None] * np.concatenate([gamma[:, k, :] for k in range(4)]), np.diag(np.sqrt(s.r_steer_rate * wu))]
    rhs = [-sq * np.concatenate([y_err[:, k] for k in range(4)]), np.zeros(n_c)]
    if terminal:
        n = a.shape[0]
        c_cost = np.zeros((4, n))
        c_cost[0, 3] = c_cost[1, 1] = c_cost[2, 2] = 1.0
        c_cost[3, 0], c_cost[3, 1] = 1.0, vx
        p = scipy.linalg.solve_discrete_are(a, b, c_cost.T @ np.diag(q) @ c_cost + 1e-9 * np.eye(n), s.r_steer_rate)
        p *= w[0]  # terminal_weight "first-stage"
        chol = np.linalg.cholesky(p).T
        blocks.append(chol @ theta_n)
        rhs.append(-chol @ (xi_free - target))
    du_ls = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)[0]
    np.testing.assert_allclose(step.du_sequence, du_ls, atol=1e-7)
    assert step.slack == 0.0 or cost == "standard"
    np.testing.assert_allclose(step.predicted, y_free[:, :2] + gamma[:, :2] @ du_ls, atol=1e-7)


def test_riccati_cost_to_go_is_scipys_and_steady_cornering_is_a_fixed_point():
    a, b, e, _ = model_matrices(8.0, CF, CR, CAR, 0.1, steering_lag_s=0.05)
    q = np.diag([1.0, 2.0, 0.5, 30.0, 0.0, 0.0]) + 1e-9 * np.eye(6)
    expected = scipy.linalg.solve_discrete_are(a, b, q, 1.25)
    np.testing.assert_allclose(riccati_cost_to_go(a, b, q, 1.25), expected, rtol=1e-8)
    push = model_and_disturbance(8.0, CF, CR, CAR, 0.1, steering_lag_s=0.05)[4] @ [0.5, -0.2]  # a crosswind
    for drive in (e[:, 0] * 0.4, e[:, 0] * 0.4 + push):
        xi = steady_cornering(a, drive)
        np.testing.assert_allclose(a @ xi + drive, xi, atol=1e-12)
        assert xi[3] == 0.0 and xi[2] == pytest.approx(0.4)  # on the path, turning with it


def test_enhanced_weights_are_beta_to_the_minus_j():
    mpc = LateralMPC(CAR, MPCSettings(cost="enhanced", beta=3.5))
    np.testing.assert_allclose(mpc.w_out, 3.5 ** -np.arange(1, 10))
    np.testing.assert_allclose(mpc.r_w, np.full(9, 1.25 / 3.5))  # input_decay off by default
    paper = LateralMPC(CAR, MPCSettings(cost="enhanced", beta=3.5, input_decay=True))
    np.testing.assert_allclose(paper.r_w, 1.25 * 3.5 ** -np.arange(1, 10))
    assert np.all(LateralMPC(CAR, MPCSettings(cost="standard")).w_out == 1.0)


def paper_steering_bound_deg(vx: float) -> float:
    """Eq. 13 and 15 by hand, for l_f = 1.2 m, l_r = 1.6 m: beta_max = 10 - 7 v^2 / 40^2 deg and
    delta = atan(2.8 tan(beta_max) / 1.6), with Table II's 0.5 rad cap."""
    beta = math.radians(10.0 - 7.0 * vx**2 / 1600.0)
    return math.degrees(min(0.5, math.atan(2.8 * math.tan(beta) / 1.6)))


def test_the_steering_bound_has_the_papers_values():
    mpc = LateralMPC(CAR, MPCSettings())
    # Hand values: 20 m/s: beta 8.25 deg, delta 14.24 deg; 35 m/s: beta 4.64 deg, delta 8.09 deg.
    assert math.degrees(mpc.steer_bound(20.0)) == pytest.approx(14.24, abs=0.01)
    assert math.degrees(mpc.steer_bound(35.0)) == pytest.approx(8.09, abs=0.01)
    for v in (12.0, 25.0, 39.0):
        assert math.degrees(mpc.steer_bound(v)) == pytest.approx(paper_steering_bound_deg(v), abs=1e-9)


@pytest.mark.parametrize("cost", ["standard", "enhanced"])
def test_every_sequence_respects_du_u_and_sideslip_limits(cost):
    """Random states within the bounds, at the paper's speeds: every QP solves (no fallback), and
    the moves, the angles and the predicted side slip (eq. 13 on the model's v_y, simulated here
    from the returned moves) stay within their limits."""
    s = MPCSettings(cost=cost, lateral_error_max_m=50.0, steering_lag_s=0.05)
    mpc = LateralMPC(CAR, s)
    rng = np.random.default_rng(5)
    tightest = 0.0
    for _ in range(300):
        vx = rng.uniform(12, 35)
        bound = math.radians(paper_steering_bound_deg(vx))
        beta_max = math.atan(1.6 * math.tan(bound) / 2.8)  # eq. 14 at the bound
        u_prev = rng.uniform(-0.5, 0.5) * bound
        x = np.array([rng.uniform(-0.3, 0.3) * vx * math.tan(beta_max), *rng.normal(0, [0.02, 0.05, 0.5]), u_prev])
        r_ref = rng.normal(0, 0.05, s.horizon)
        cf, cr = rng.uniform(5e4, 1.1e5, 2)
        step = mpc.step(x, u_prev, vx, cf, cr, r_ref)
        assert step.status.ok and not step.fallback
        assert step.steer_bound_rad == pytest.approx(bound, abs=1e-12)
        u = u_prev + np.cumsum(step.du_sequence)
        assert np.all(np.abs(step.du_sequence) <= s.steer_step_max_rad + 1e-9)
        assert np.all(np.abs(u) <= bound + 1e-9)
        a, b, e, _ = model_matrices(vx, cf, cr, CAR, s.sample_time_s, steering_lag_s=0.05)
        xi = np.append(x, u_prev)
        allowed = vx * math.tan(beta_max) * (1.0 + (step.slack if cost == "enhanced" else 0.0))
        for j in range(s.horizon):
            xi = a @ xi + b[:, 0] * (step.du_sequence[j] if j < s.control_horizon else 0.0) + e[:, 0] * r_ref[j]
            assert abs(xi[0]) <= allowed + 1e-6
            tightest = max(tightest, abs(xi[0]) / allowed)
    assert tightest > 0.5  # the side-slip rows were near binding somewhere: the check had teeth


def test_slack_is_zero_when_feasible_and_positive_only_when_not():
    s = MPCSettings(cost="enhanced", lateral_error_max_m=0.5)
    mpc = LateralMPC(CAR, s)
    # 0.3 m off the path: the 0.5 m bound can hold (it is even active-free) -> no slack.
    ok = mpc.step(np.array([0.0, 0.0, 0.0, 0.3]), 0.0, 15.0, CF, CR, np.zeros(9))
    assert ok.status.ok and ok.slack == 0.0
    # Heading away from the path at 0.45 m: the bound becomes active in the prediction but can still
    # hold with hard limits (check with the standard cost) -> the exact penalty keeps eps at 0.
    x_active = np.array([0.0, 0.03, 0.0, 0.45])
    hard = LateralMPC(CAR, dataclasses.replace(s, cost="standard")).step(x_active, 0.0, 15.0, CF, CR, np.zeros(9))
    assert hard.status.ok
    soft = mpc.step(x_active, 0.0, 15.0, CF, CR, np.zeros(9))
    assert soft.slack == pytest.approx(0.0, abs=1e-9)
    # 0.7 m off and heading away: the bound widens to where the car is (0.7 m, so that a car
    # beyond it is not forced back at any cost), but no input keeps |y| <= 0.7 at the first stage
    # -> hard QP infeasible, soft one solves with eps > 0.
    x_bad = np.array([0.0, 0.1, 0.0, 0.7])
    hard_bad = LateralMPC(CAR, dataclasses.replace(s, cost="standard")).step(x_bad, 0.0, 15.0, CF, CR, np.zeros(9))
    assert not hard_bad.status.ok and hard_bad.fallback
    soft_bad = mpc.step(x_bad, 0.0, 15.0, CF, CR, np.zeros(9))
    assert soft_bad.status.ok and soft_bad.slack > 0.0
    # The slack is a share of the bound: |y| <= 0.7 (1 + eps).
    assert np.max(np.abs(soft_bad.predicted[:, 0])) <= 0.7 * (1 + soft_bad.slack) + 1e-7
    assert np.max(np.abs(soft_bad.predicted[:, 0])) > 0.7 + 1e-3


def test_infeasible_state_constraints_are_replanned_without_them():
    s = MPCSettings(cost="standard", lateral_error_max_m=0.5)
    # 3 m left of the path, heading away: |y| <= 3 (the bound widened to the car) cannot hold.
    x_out = np.array([0.0, 0.3, 0.0, 3.0])
    bad = LateralMPC(CAR, s).step(x_out, 0.0, 15.0, CF, CR, np.zeros(9))
    assert bad.fallback and not bad.status.ok
    # The move is the plan under the input constraints alone, not an old plan replayed.
    free = dataclasses.replace(s, lateral_error_max_m=1e6, sideslip_state_bound=False)
    replanned = LateralMPC(CAR, free).step(x_out, 0.0, 15.0, CF, CR, np.zeros(9))
    assert replanned.status.ok
    assert bad.steer_rad == pytest.approx(replanned.steer_rad, abs=1e-9)
    assert bad.steer_rad < 0  # steering back, to the right


def test_failed_solve_falls_back_to_the_shifted_sequence(monkeypatch):
    import avctl.control.mpc as mpc_module
    from avctl.control.qp import QPResult, QPStatus

    s = MPCSettings(cost="standard", lateral_error_max_m=0.5)
    mpc = LateralMPC(CAR, s)
    good = mpc.step(np.array([0.0, 0.0, 0.0, 0.3]), 0.0, 15.0, CF, CR, np.zeros(9))
    failed = QPResult(np.full(s.control_horizon, np.nan), QPStatus.INFEASIBLE, 0, 0.0)
    monkeypatch.setattr(mpc_module, "solve_qp", lambda *args: failed)
    bad = mpc.step(np.array([0.0, 0.0, 0.0, 0.3]), good.steer_rad, 15.0, CF, CR, np.zeros(9))
    assert bad.fallback and not bad.status.ok
    assert bad.steer_rad == pytest.approx(good.steer_rad + good.du_sequence[1])


def test_stability_bounds_follow_eq_13_and_15():
    assert math.degrees(sideslip_bound_rad(0.0)) == pytest.approx(10.0)
    assert math.degrees(sideslip_bound_rad(40.0)) == pytest.approx(3.0)
    assert sideslip_bound_rad(200.0) > 0
    v = 20.0
    beta = sideslip_bound_rad(v)
    delta = sideslip_steering_bound_rad(v, 1.2, 1.6)
    # Eq. 14 with delta_r = 0 at the bound gives back beta_max.
    assert kinematic_sideslip_rad(delta, 1.2, 1.6) == pytest.approx(beta)
    assert math.atan(1.6 * math.tan(delta) / 2.8) == pytest.approx(beta)


def test_the_steering_bound_is_eq_15_at_speed_and_the_lock_at_walking_pace():
    lock = 0.6
    mpc = LateralMPC(BicycleParams(1575.0, 2875.0, 1.2, 1.6, lock), MPCSettings())
    # 20 m/s: eq. 15 (0.27 rad) under Table II's pi/6.
    assert mpc.steer_bound(20.0) == pytest.approx(sideslip_steering_bound_rad(20.0, 1.2, 1.6))
    # 5 m/s: the steering that turns the car at 4 m/s^2, atan(2.8 * 4 / 25) = 0.42 rad > eq. 15's 0.29.
    assert mpc.steer_bound(5.0) == pytest.approx(math.atan(2.8 * 4.0 / 25.0))
    assert mpc.steer_bound(5.0) > sideslip_steering_bound_rad(5.0, 1.2, 1.6) + 0.1
    # 2 m/s: the car's lock (above Table II's pi/6: the geometric limit); the paper's rule keeps eq. 15.
    assert mpc.steer_bound(2.0) == pytest.approx(lock)
    paper = LateralMPC(CAR, MPCSettings(sideslip_free_lateral_accel_mps2=0.0))
    assert paper.steer_bound(2.0) == pytest.approx(sideslip_steering_bound_rad(2.0, 1.2, 1.6))


def test_a_fallback_keeps_the_steering_within_a_bound_that_shrank(monkeypatch):
    """The shifted plan of a failed step is clipped to the new bound: at 35 m/s eq. 15 allows
    8.1 deg, and the last plan (made at 12 m/s, near its 19 deg) would leave it."""
    import avctl.control.mpc as mpc_module
    from avctl.control.qp import QPResult, QPStatus

    s = MPCSettings(cost="standard", lateral_error_max_m=50.0)
    mpc = LateralMPC(CAR, s)
    u_prev = math.radians(17.0)
    good = mpc.step(np.array([0.0, 0.0, 0.0, 2.0]), u_prev, 12.0, CF, CR, np.full(9, 0.3))
    failed = QPResult(np.full(s.control_horizon, np.nan), QPStatus.INFEASIBLE, 0, 0.0)
    monkeypatch.setattr(mpc_module, "solve_qp", lambda *args: failed)
    bound = mpc.steer_bound(35.0)
    bad = mpc.step(np.array([0.0, 0.0, 0.0, 2.0]), good.steer_rad, 35.0, CF, CR, np.zeros(9))
    assert bad.fallback
    # Toward the bound by one actuator step at most, never beyond where it started.
    assert abs(bad.steer_rad) <= max(bound, abs(good.steer_rad) - s.steer_step_max_rad) + 1e-12
    assert abs(bad.steer_rad - good.steer_rad) <= s.steer_step_max_rad + 1e-12


def test_the_heading_weight_grows_with_speed_from_any_positive_scale():
    for scale in (0.5, 4.0):
        w = LateralMPC(CAR, MPCSettings(heading_weight_speed_mps=scale)).stage_weights(10.0)
        assert w[1] == pytest.approx(MPCSettings().q_heading * (1 + (10.0 / scale) ** 2))
    assert LateralMPC(CAR, MPCSettings(heading_weight_speed_mps=0.0)).stage_weights(10.0)[1] == MPCSettings().q_heading


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("horizon", 101, "horizon must be <= 100"), ("control_horizon", 12, "must not exceed horizon")],
)
def test_horizons_out_of_range_are_refused(field, value, message):
    MPCSettings(horizon=100, control_horizon=9)  # the largest horizon is fine
    with pytest.raises(ValueError, match=message):
        MPCSettings(**{field: value})


def test_steady_cornering_is_odd_in_the_path_yaw_rate():
    a, _, e, _ = model_matrices(12.0, CF, CR, CAR, 0.1, steering_lag_s=0.05)
    left, right = steady_cornering(a, e[:, 0] * 0.3), steady_cornering(a, e[:, 0] * -0.3)
    np.testing.assert_allclose(right, -left, atol=1e-12)
    assert left[2] == pytest.approx(0.3) and right[2] == pytest.approx(-0.3)


def predicted_yaw_rates(s, x, u_prev, vx, r_ref, du):
    a, b, e, _ = model_matrices(vx, CF, CR, CAR, s.sample_time_s, steering_lag_s=s.steering_lag_s)
    xi, out = np.append(x, u_prev), []
    for j in range(s.horizon):
        xi = a @ xi + b[:, 0] * (du[j] if j < s.control_horizon else 0.0) + e[:, 0] * r_ref[j]
        out.append(xi[2])
    return np.array(out)


def test_the_yaw_rate_stays_within_the_friction_bound():
    """On mu 0.3 at 20 m/s the tyres turn the car at most 0.9 x 0.3 g / v = 0.132 rad/s: a plan
    that recovers a 1.5 m offset in a bend stays within it; without the bound it does not."""
    x, vx, r_ref = np.array([0.0, 0.0, 0.1, 1.5, 0.0]), 20.0, np.full(9, 0.1)
    r_max = 0.9 * 0.3 * 9.81 / vx
    bounded = MPCSettings(cost="standard", lateral_error_max_m=50.0, steering_lag_s=0.05, yaw_rate_friction_share=0.9)
    step = LateralMPC(CAR, bounded).step(x, 0.0, vx, CF, CR, r_ref, mu=0.3)
    assert step.status.ok and not step.fallback
    assert np.all(np.abs(predicted_yaw_rates(bounded, x, 0.0, vx, r_ref, step.du_sequence)) <= r_max + 1e-6)
    free = dataclasses.replace(bounded, yaw_rate_friction_share=0.0)
    loose_step = LateralMPC(CAR, free).step(x, 0.0, vx, CF, CR, r_ref, mu=0.3)
    assert np.max(np.abs(predicted_yaw_rates(free, x, 0.0, vx, r_ref, loose_step.du_sequence))) > r_max + 0.01


def test_the_rejoining_reference_closes_an_offset_at_a_bounded_rate():
    from avctl.control.mpc import REJOIN_HEADING_MAX_RAD, rejoin_reference

    # 1.5 m off at 25 m/s, not moving across, a = 3 m/s^2, over a 2 s horizon.
    ref = rejoin_reference(1.5, 0.0, 25.0, 0.1, 20, 3.0)
    e = np.concatenate([[1.5], ref[:, 0]])
    rate = np.diff(e) / 0.1
    assert np.all(np.diff(e) <= 1e-12) and e[-1] < 0.3  # toward the path, never past it
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], rate]))) <= 3.0 * 0.1 + 1e-9)  # |accel| <= a
    assert np.all(np.abs(rate) <= np.sqrt(3.0 * np.abs(e[:-1])) + 1e-9)
    moving = ref[:, 0] > 0.0
    np.testing.assert_allclose(ref[moving, 1], np.arctan(rate[moving] / 25.0))  # that speed's heading
    odd = rejoin_reference(-1.5, 0.0, 25.0, 0.1, 20, 3.0)
    np.testing.assert_allclose(odd, -ref)
    # At walking pace the crossing heading is capped; a centimetre closes within a step (None).
    slow = rejoin_reference(1.0, 0.0, 1.0, 0.1, 30, 3.0)
    assert np.min(slow[:, 1]) == pytest.approx(-REJOIN_HEADING_MAX_RAD)
    assert rejoin_reference(0.01, 0.0, 20.0, 0.1, 9, 3.0) is None
    assert rejoin_reference(1.5, 0.0, 25.0, 0.1, 9, 0.0) is None  # off: the paper's zero reference


@pytest.mark.parametrize("cost", ["enhanced", "standard"])
def test_a_car_far_off_its_lane_at_speed_rejoins_it_without_spinning(cost):
    # Measured before: 1.5 m off at 25 m/s, the soft lateral bound (1 m) asked for the whole
    # offset at once, the lateral acceleration swung by +-8.8 m/s^2 and the E-MPC spun the car.
    from avctl.sim.loop import run

    over = ["scenario.speed_kph=90", "scenario.lateral_offset_m=1.5", "scenario.duration_s=6"]
    r = run("straight", "e-mpc" if cost == "enhanced" else "mpc", overrides=over)
    assert r.status == "ok", r.message
    assert r.metrics["lateral_max_after_settle_m"] < 0.05
    assert r.trace.ay_mps2.abs().max() < 6.0


@pytest.mark.parametrize(("raw", "expected"), [(0.3, 0.12), (-0.3, 0.08), (0.105, 0.105), (float("nan"), 0.1)])
def test_the_steering_limits_move_the_angle_one_step_either_way(raw, expected):
    # From 0.1 rad, at most 0.02 rad a sample, within +-0.12 rad (a surviving mutant, seed 2: the
    # rate limit's lower side dropped, every step then the largest one to the left).
    from avctl.control.stability import SteeringLimits

    limits = SteeringLimits(1.2, 1.6, 0.5, 0.6, False, 0.0, step_max_rad=0.02)
    assert limits.apply(raw, 0.1, 0.12) == pytest.approx(expected)
