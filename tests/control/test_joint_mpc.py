"""The joint LPV-MPC: its prediction against the plant, its constraints, its slack and fallback."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import avctl
from avctl.control.factory import LATERAL_LAWS, ControllerSetup
from avctl.control.joint import JointDriving
from avctl.control.joint_mpc import JointLimits, JointMPC
from avctl.control.lpv_model import BicycleParams
from avctl.control.qp import QPResult, QPStatus
from avctl.settings.control import JointSettings, MPCSettings
from avctl.vehicle.params import GRAVITY_MPS2

CAR = BicycleParams(1575.0, 2875.0, 1.2, 1.6, steer_lock_rad=0.6)
LIMITS = JointLimits(3.0, 10.0, 10.0, (0.3, 0.15))
SETTINGS = MPCSettings(steering_lag_s=0.05)


def joint(**kw) -> JointMPC:  # type: ignore[no-untyped-def]
    return JointMPC(CAR, SETTINGS, JointSettings(**kw), LIMITS)


class Recording:
    """The shipped joint MPC, keeping each step's prediction."""

    name = "joint-mpc"

    def __init__(self, setup: ControllerSetup) -> None:
        self.inner: JointDriving = LATERAL_LAWS["joint-mpc"](setup)  # type: ignore[assignment]
        self.drives, self.enforces_limits, self.horizon = True, True, self.inner.horizon
        self.predictions: list[np.ndarray] = []

    def reset(self) -> None:
        self.inner.reset()
        self.predictions = []

    def drive(self, ctx, lon, v_ref, station_error):  # type: ignore[no-untyped-def]
        out = self.inner.drive(ctx, lon, v_ref, station_error)
        self.predictions.append(self.inner.last_step.predicted.copy())  # type: ignore[union-attr]
        return out

    def diagnostics(self) -> dict[str, float]:
        return self.inner.diagnostics()


@pytest.mark.parametrize(
    ("scenario", "overrides", "speed_tol", "lateral_tol"),
    [
        ("straight", ["scenario.duration_s=20"], 0.15, 0.01),  # speed steps 50-80-40 km/h
        ("circle", ["scenario.duration_s=12"], 0.15, 0.03),  # 50 m radius at 50 km/h: 3.9 m/s^2
    ],
)
def test_the_models_prediction_follows_the_plant(scenario, overrides, speed_tol, lateral_tol):
    """Five steps (0.5 s) ahead, the predicted speed and cross-track error are the plant's."""
    cfg = avctl.load_config(overrides=overrides, scenario=scenario)
    sc = avctl.load_scenario(scenario, cfg)
    rec = Recording(ControllerSetup(sc, cfg, cfg.nominal.vehicle, cfg.sim.sample_time_s))
    result = avctl.simulate(sc, cfg, controller=rec)
    assert result.status == "ok"
    trace = result.trace
    ahead = 5
    v, e_y = trace["vx_mps"].to_numpy(), trace["lateral_error_m"].to_numpy()
    speed_miss, lateral_miss = [], []
    for k in range(20, len(rec.predictions) - ahead):
        predicted = rec.predictions[k][ahead - 1]
        speed_miss.append(abs(predicted[2] - v[k + ahead]))
        lateral_miss.append(abs(predicted[0] - e_y[k + ahead]))
    assert np.percentile(speed_miss, 95) < speed_tol
    assert np.percentile(lateral_miss, 95) < lateral_tol
    # The speed changes it predicted are real ones (not a model that predicts the speed held).
    assert np.ptp(v) > 5.0 if scenario == "straight" else True


HALF_FACET = math.radians(JointSettings().friction_facet_spacing_deg / 2)


def test_the_friction_polygon_holds_in_a_braking_turn():
    """A bend at a speed well above the planner's, on mu_hat 0.6: the QP brakes and steers with
    its predicted accelerations within the ellipse's facets (a polygon at most 1/cos(half the
    facets' spacing) outside the circle)."""
    mpc = joint()
    v, kappa = 16.0, np.full(9, 0.02)  # 5.1 m/s^2 of lateral acceleration at 16 m/s
    x = np.array([0.0, 0.0, v * 0.02, 0.0, 0.0])
    v_ref = np.linspace(15.0, 11.0, 9)  # the planner wants 4 m/s less within 0.9 s
    out = mpc.step(x, (0.08, -1.0), v, 8e4, 8e4, kappa, v_ref, 15.5, None, -1.0, None, 0.6)
    assert out.status.ok and not out.fallback
    grip = JointSettings().friction_margin * 0.6 * GRAVITY_MPS2
    total = np.hypot(out.predicted[:, 3], out.predicted[:, 4])
    assert np.all(total <= grip / math.cos(HALF_FACET) + 1e-6)
    assert out.accel_mps2 < -1.0  # it still brakes, within what the bend leaves
    # Without the polygon (a road of mu 5 would allow all of it) it brakes harder.
    free = joint().step(x, (0.08, -1.0), v, 8e4, 8e4, kappa, v_ref, 15.5, None, -1.0, None, 5.0)
    assert np.max(np.hypot(free.predicted[:, 3], free.predicted[:, 4])) > np.max(total) + 0.2


def test_a_front_driven_car_leaves_its_front_tyres_the_side_force_when_it_accelerates_in_a_turn():
    """Out of a bend on mu_hat 0.5 with the plan 4 m/s faster: the front tyres carry all the
    traction on 4/7 of the weight (``axle_grip_share``: 1.75 driving), so the predicted
    accelerations stay within the ellipse ``(1.75 a_x)^2 + a_y^2 <= grip^2``, not the circle."""
    from avctl.vehicle import load_vehicle
    from avctl.vehicle.params import axle_grip_share

    share = axle_grip_share(load_vehicle())
    assert share == pytest.approx((1.75, 1.05))  # front drive; 60 % of the braking on the front
    v, kappa = 12.0, np.full(9, 0.025)  # 3.6 m/s^2 of lateral acceleration
    x = np.array([0.0, 0.0, v * 0.025, 0.0, 0.0])
    v_ref = np.linspace(12.5, 16.0, 9)
    grip = JointSettings().friction_margin * 0.5 * GRAVITY_MPS2
    steps = {}
    for name, scale in (("axles", share), ("circle", (1.0, 1.0))):
        limits = dataclasses.replace(LIMITS, grip_share=scale)
        mpc = JointMPC(CAR, SETTINGS, JointSettings(), limits)
        steps[name] = mpc.step(x, (0.06, 0.3), v, 8e4, 8e4, kappa, v_ref, 12.2, None, 0.3, None, 0.5)
        assert steps[name].status.ok and not steps[name].fallback
    ax, ay = steps["axles"].predicted[:, 3], steps["axles"].predicted[:, 4]
    assert np.all(np.hypot(share[0] * np.maximum(ax, 0.0), ay) <= grip / math.cos(HALF_FACET) + 1e-6)
    assert np.max(steps["circle"].predicted[:, 3]) > np.max(ax) + 0.3  # the circle would let it drive harder
    assert np.max(ax) > 0.3  # and it still drives


def test_path_first_the_ellipse_limits_the_pedals_and_never_the_steering():
    """0.1 m outside a bend that takes 5.4 m/s^2 at 16 m/s, on mu_hat 0.6 (5.6 m/s^2 of grip):
    the steering is what it is on a road of ample grip, and the grip comes out of the speed (it
    drives less), not out of the path. (Facets on the model's ``v r`` steered 0.11 rad here
    against 0.16 with ample grip.)"""
    v, kappa = 16.0, np.full(9, 0.021)
    x = np.array([0.0, 0.0, v * 0.021, -0.1, 0.0])  # e_y: outside the bend
    v_ref = np.full(9, 16.5)  # the plan would have it speed up
    out = {mu: joint().step(x, (0.07, 0.5), v, 8e4, 8e4, kappa, v_ref, 16.2, None, 0.5, None, mu)
           for mu in (0.6, 5.0)}  # fmt: skip
    assert all(o.status.ok and not o.fallback for o in out.values())
    assert out[0.6].steer_rad == pytest.approx(out[5.0].steer_rad, abs=1e-3)
    assert out[0.6].steer_rad < out[0.6].steer_bound_rad - 0.05  # not held by the bound either
    assert out[0.6].accel_mps2 < out[5.0].accel_mps2 - 0.2
    assert out[0.6].predicted[-1, 2] < out[5.0].predicted[-1, 2] - 0.1  # slower by the horizon's end


def test_the_speed_disturbance_is_held_while_the_tyres_are_near_their_grip():
    """Conditional integration: a speed the car misses at the grip is the tyres' limit, which a
    raised command would only spin away; on a light step it is learnt as before."""
    cfg = avctl.load_config(scenario="circle")
    sc = avctl.load_scenario("circle", cfg)
    setup = ControllerSetup(sc, cfg, cfg.nominal.vehicle, cfg.sim.sample_time_s)
    law: JointDriving = LATERAL_LAWS["joint-mpc"](setup)  # type: ignore[assignment]
    hold = law.mpc.joint.disturbance_hold_grip_share
    for use, learns in ((hold + 0.1, False), (hold - 0.1, True)):
        law.reset()
        law.d_accel, law._speed_predicted = 0.2, 15.0
        law._update_speed_disturbance(14.99, use)  # 1 m/s^2 less than predicted
        assert (law.d_accel < 0.2) is learns, use
        assert law.d_accel == 0.2 or learns


def test_the_slack_is_zero_when_the_hard_problem_is_feasible_and_the_speed_stays_below_the_plan():
    mpc = joint()
    rng = np.random.default_rng(1)
    tol = JointSettings().speed_tolerance_mps
    for _ in range(50):
        v = float(rng.uniform(5, 25))
        x = rng.normal(0, [0.05, 0.01, 0.02, 0.05, 0.01])
        v_ref = v + np.cumsum(rng.normal(0, 0.1, 9)) - 0.3  # some of it below the car's speed
        out = mpc.step(x, (0.0, 0.0), v, 8e4, 8e4, np.zeros(9), v_ref, v - 0.3, None, 0.0)
        assert out.status.ok
        assert out.slack == pytest.approx(0.0, abs=1e-9)
        # Never above the plan where the car can be below it (the bound is the lowest speed the
        # lag and the jerk reach, where that is higher).
        reachable = v_ref + tol >= v
        assert np.all(out.predicted[reachable, 2] <= v_ref[reachable] + tol + 1e-6)
        assert np.all(out.predicted[:, 2] <= np.maximum(v_ref + tol, v) + 1e-6)


def test_the_speed_bound_never_asks_the_car_to_brake():
    """2 m/s above the plan on a straight, with no weight on the speed: the bound keeps the car
    from speeding up past the plan, it does not brake it (the planner lowering its speed on a
    falling friction estimate had the bound brake the car past the grip mid-manoeuvre)."""
    out = joint(q_speed=0.0).step(np.zeros(5), (0.0, 0.0), 17.0, 8e4, 8e4, np.zeros(9), np.full(9, 15.0), 15.0)
    assert out.status.ok and out.slack == pytest.approx(0.0, abs=1e-9)
    assert abs(out.accel_mps2) < 0.01
    assert np.all(out.predicted[:, 2] <= 17.0 + 1e-6)  # nor does it let the car speed up


def test_the_speed_loop_asks_for_accelerations_in_proportion_to_the_grip():
    """The same 2 m/s above the plan on roads of mu_hat 1, 0.5 and 0.3: the braking it plans
    falls with the grip (``joint.speed_weight_friction_power`` 4: the loop's bandwidth scales
    with mu), and with the power 0 it is the same on every road."""

    def peak_decel(mu: float, **kw) -> float:  # type: ignore[no-untyped-def]
        out = joint(**kw).step(np.zeros(5), (0.0, 0.0), 17.0, 8e4, 8e4, np.zeros(9), np.full(9, 15.0), 15.0,
                               None, 0.0, None, mu)  # fmt: skip
        assert out.status.ok
        return -float(np.min(out.predicted[:, 3]))

    dry, wet, icy = peak_decel(1.0), peak_decel(0.5), peak_decel(0.3)
    assert dry > 2.0
    assert 0.4 < wet / dry < 0.75 and icy < 0.6 * wet
    assert peak_decel(0.5, speed_weight_friction_power=0.0) == pytest.approx(dry)
    mpc = joint()
    assert mpc.speed_weight(0.5) == pytest.approx(JointSettings().q_speed / 16)
    assert mpc.speed_weight(1.3) == JointSettings().q_speed  # an estimate above 1 is a dry road


def test_a_plan_braking_at_a_steady_rate_is_followed_without_lag_on_a_wet_road():
    """The car on a plan that brakes at 2 m/s^2 through the horizon and on, already braking so, on
    mu_hat 0.4 (the speed weight a 40th of the dry one): the horizon ends on the plan's ramp, so
    the prediction stays on the plan. With the terminal cost's steady speed the prediction let go
    of the brake and ran 0.39 m/s above the plan by its end (on the general run at mu 0.4, 0.54
    m/s above the plan through every braking into a bend, and 2.35 m off the path in the last)."""
    n = SETTINGS.horizon

    def prediction(**kw) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
        plan = 15.0 - 2.0 * SETTINGS.sample_time_s * np.arange(1, n + 1)
        out = joint(**kw).step(np.zeros(5), (0.0, -2.0), 15.0, 8e4, 8e4, np.zeros(n), plan, 15.0, None, -2.0, None, 0.4)
        assert out.status.ok
        return out.predicted[:, 2] - plan, out.predicted[:, 3]

    over, accel = prediction()
    assert np.max(np.abs(over)) < 0.02 and np.allclose(accel, -2.0, atol=0.05)
    over, accel = prediction(plan_terminal=False)
    assert over[-1] > 0.2 and accel[-1] > -1.5


def test_a_hard_braking_is_planned_to_end_no_faster_than_the_pedals_release_the_brake():
    """Braking at 8 m/s^2 with the car 1 m/s above a plan that holds its speed: the predicted
    acceleration rises at most 3 m/s^3 (the pedal logic's limit on the wheel force's rise), where
    the model alone would release it within the brakes' lag; on ISO 3888-2, entered 4 m/s above
    the plan, the car kept to within 2 m/s of it (it fell to 1.5 m/s against a plan of 8.4)."""
    rise = dataclasses.replace(LIMITS, rise_jerk_mps3=3.0)

    def accelerations(limits: JointLimits) -> np.ndarray:
        mpc = JointMPC(CAR, SETTINGS, JointSettings(), limits)
        out = mpc.step(np.zeros(5), (0.0, -8.0), 16.0, 8e4, 8e4, np.zeros(9), np.full(9, 15.0), 15.0, None, -8.0)
        assert out.status.ok
        return np.concatenate(([-8.0], out.predicted[:, 3]))

    ts = SETTINGS.sample_time_s
    assert np.max(np.diff(accelerations(rise))) <= 3.0 * ts * (1 + 1e-6)
    assert np.max(np.diff(accelerations(LIMITS))) > 2.0 * 3.0 * ts
    from avctl.sim.loop import run

    res = run("iso3888-2", "joint-mpc", None, [], 0)
    assert res.status == "ok"
    assert np.min(res.trace["vx_mps"].to_numpy() - res.trace["v_ref_mps"].to_numpy()) > -1.5


def test_every_sequence_respects_the_steering_acceleration_and_jerk_limits():
    mpc = joint()
    rng = np.random.default_rng(2)
    jerk_step = LIMITS.jerk_max_mps3 * SETTINGS.sample_time_s
    for _ in range(50):
        v = float(rng.uniform(3, 30))
        x = rng.normal(0, [0.3, 0.05, 0.1, 0.5, 0.05])
        v_ref = np.full(9, float(rng.uniform(0, 30)))
        u = (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-3, 2)))
        out = mpc.step(x, u, v, 8e4, 8e4, rng.normal(0, 0.01, 9), v_ref, float(v_ref[0]), None, u[1])
        steer = u[0] + np.cumsum(out.du_steer)
        accel = u[1] + np.cumsum(out.du_accel)
        assert np.all(np.abs(out.du_steer) <= SETTINGS.steer_step_max_rad + 1e-9)
        assert np.all(np.abs(steer) <= max(out.steer_bound_rad, abs(u[0])) + 1e-9)
        assert np.all(np.abs(out.du_accel) <= jerk_step + 1e-9)
        assert np.all(accel <= LIMITS.accel_max_mps2 + 1e-9) and np.all(accel >= -LIMITS.decel_max_mps2 - 1e-9)


def test_a_failed_solve_falls_back_to_the_shifted_sequences(monkeypatch):
    mpc = joint()
    x, kappa, v_ref = np.zeros(5), np.zeros(9), np.full(9, 15.0)
    good = mpc.step(x, (0.0, 0.0), 14.0, 8e4, 8e4, kappa, v_ref, 15.0)
    assert good.status.ok and good.du_accel[0] > 0  # it speeds up toward the plan
    failed = QPResult(np.zeros(mpc.n_z), QPStatus.INFEASIBLE, 0, 0.0)
    monkeypatch.setattr("avctl.control.joint_mpc.solve_qp", lambda *a: failed)
    out = mpc.step(x, (good.steer_rad, good.accel_mps2), 14.0, 8e4, 8e4, kappa, v_ref, 15.0)
    assert out.fallback and math.isnan(out.slack)
    np.testing.assert_allclose(out.du_accel[:-1], good.du_accel[1:])
    np.testing.assert_allclose(out.du_steer[:-1], good.du_steer[1:])


def test_the_joint_mpc_drives_the_paper_lane_change_through_the_pedal_logic():
    result = avctl.simulate("paper-lane-change", controller="joint-mpc")
    assert result.status == "ok"
    m = result.metrics
    assert m["qp_failures"] == 0
    assert m["lateral_max_abs_m"] < 0.02
    assert m["speed_mse_mps2"] < 0.03
    assert m["pedal_reversals"] <= 3  # the coasting band and one pedal at a time hold
    assert m["longitudinal_jerk_rms_mps3"] < 1.2


def test_joint_settings_out_of_range_are_refused():
    with pytest.raises(ValueError, match="r_jerk"):
        JointSettings(r_jerk=0.0)
    with pytest.raises(ValueError, match="friction_margin"):
        JointSettings(friction_margin=-1.0)
    with pytest.raises(ValueError, match="disturbance_hold_grip_share"):
        JointSettings(disturbance_hold_grip_share=-0.1)
    with pytest.raises(ValueError, match="cost"):
        JointSettings(cost="both")  # type: ignore[arg-type]
