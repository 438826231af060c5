"""The cornering-stiffness RLS."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

import avctl
from avctl.control.estimation import RLSSettings, StiffnessRLS


def feed(rls, cf, cr, n, rng, noise_force=0.0, noise_alpha=0.0, amplitude=0.03):
    for _ in range(n):
        af, ar = rng.uniform(-amplitude, amplitude, 2)
        fyf = 2 * cf * af + rng.normal(0, noise_force) if noise_force else 2 * cf * af
        fyr = 2 * cr * ar + rng.normal(0, noise_force) if noise_force else 2 * cr * ar
        rls.update(
            fyf,
            fyr,
            af + rng.normal(0, noise_alpha) if noise_alpha else af,
            ar + rng.normal(0, noise_alpha) if noise_alpha else ar,
        )


def test_converges_to_true_stiffness():
    rng = np.random.default_rng(0)
    rls = StiffnessRLS(40000.0, 40000.0)
    feed(rls, 80000.0, 65000.0, 200, rng)
    assert rls.cf == pytest.approx(80000.0, rel=0.02)
    assert rls.cr == pytest.approx(65000.0, rel=0.02)


def test_tracks_a_step_change():
    rng = np.random.default_rng(1)
    rls = StiffnessRLS(80000.0, 65000.0)
    feed(rls, 80000.0, 65000.0, 200, rng)
    feed(rls, 50000.0, 45000.0, 300, rng)  # a wet patch: 30 s at 10 Hz
    assert rls.cf == pytest.approx(50000.0, rel=0.02)
    assert rls.cr == pytest.approx(45000.0, rel=0.02)


def test_stays_put_without_excitation():
    rng = np.random.default_rng(2)
    rls = StiffnessRLS(80000.0, 65000.0)
    feed(rls, 80000.0, 65000.0, 100, rng)
    before = (rls.cf, rls.cr)
    # Straight driving: slip angles inside the dead zone, forces that are pure noise.
    for _ in range(2000):
        rls.update(rng.normal(0, 200), rng.normal(0, 200), rng.normal(0, 0.001), rng.normal(0, 0.001))
    assert (rls.cf, rls.cr) == before


def test_tolerates_measurement_noise():
    rng = np.random.default_rng(3)
    rls = StiffnessRLS(40000.0, 40000.0)
    feed(rls, 80000.0, 65000.0, 600, rng, noise_force=50.0, noise_alpha=0.0005)
    assert rls.cf == pytest.approx(80000.0, rel=0.05)
    assert rls.cr == pytest.approx(65000.0, rel=0.05)


def test_bounds_and_disable():
    rls = StiffnessRLS(80000.0, 65000.0, RLSSettings(stiffness_max_n_rad=100000.0))
    rng = np.random.default_rng(4)
    feed(rls, 500000.0, 500000.0, 100, rng)
    assert rls.cf == 100000.0 and rls.cr == 100000.0
    off = StiffnessRLS(80000.0, 65000.0, RLSSettings(enabled=False))
    feed(off, 50000.0, 50000.0, 100, rng)
    assert (off.cf, off.cr) == (80000.0, 65000.0)
    with pytest.raises(ValueError, match="forgetting_factor"):
        RLSSettings(forgetting_factor=1.5)


def test_no_update_past_half_the_grip():
    # A saturating tyre: force = 2 c alpha up to half its 8 kN grip, then a fifth of that slope.
    # Fed with the grip, the RLS keeps the linear stiffness; without it, it follows the secant down.
    def saturating(alpha, c=70000.0, grip=8000.0):
        linear = 2 * c * abs(alpha)
        return float(np.sign(alpha) * min(linear, 0.5 * grip + 0.2 * (linear - 0.5 * grip)))

    gated, blind = StiffnessRLS(70000.0, 70000.0), StiffnessRLS(70000.0, 70000.0)
    for alpha in np.linspace(0.006, 0.049, 300):
        f = saturating(alpha)
        gated.update(f, f, alpha, alpha, grip_n=(8000.0, 8000.0))
        blind.update(f, f, alpha, alpha)
    assert gated.cf == pytest.approx(70000.0, rel=0.02)
    assert blind.cf < 0.8 * 70000.0


def _turn(mu_road, share=0.9, ax=0.0):
    """The measurement of the nominal car in a steady left turn at ``share`` of the grip of a road of
    friction mu_road, read off its own tyre model (the estimator's model is the truth here); with
    ``ax`` the front (driven) tyres also carry the traction, by combined slip."""
    from avctl.control.estimation import FrictionEstimator
    from avctl.vehicle.params import load_vehicle
    from avctl.vehicle.plant import Measurement
    from avctl.vehicle.tire import combined_forces, nominal_cornering_stiffness

    car = load_vehicle()
    est = FrictionEstimator(1.0, car)
    ay = share * mu_road * 9.81
    (fl, fr), (rl, rr) = est.wheel_loads(ax, ay)
    front_share = car.cg_to_rear_axle_m / car.wheelbase_m
    fx_wheel = 0.5 * car.mass_kg * ax  # front drive

    def bisect(fun, target, hi):
        lo = 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if fun(mid) < target else (lo, mid)
        return lo

    def axle_fy(alpha, fz_l, fz_r, fx):
        # Each wheel at the slip ratio that gives it its traction share at this slip angle.
        total = 0.0
        for fz in (fz_l, fz_r):
            kappa = (
                bisect(lambda k, fz=fz: combined_forces(k, alpha, fz, mu_road, est.kernel)[0], fx, 0.5) if fx else 0.0
            )
            total += combined_forces(kappa, alpha, fz, mu_road, est.kernel)[1]
        return total

    ff, fr_ = car.mass_kg * ay * front_share, car.mass_kg * ay * (1 - front_share)

    def slip_for(force, fz_l, fz_r, fx=0.0):
        return bisect(lambda a: axle_fy(a, fz_l, fz_r, fx), force, 0.5)

    m = Measurement(
        t=0.0, x_m=0.0, y_m=0.0, psi_rad=0.0, vx_mps=15.0, vy_mps=0.0, r_rad_s=ay / 15.0, ax_mps2=ax, ay_mps2=ay,
        delta_rad=0.0, fy_front_n=ff, fy_rear_n=fr_, alpha_front_rad=slip_for(ff, fl, fr, fx_wheel),
        alpha_rear_rad=slip_for(fr_, rl, rr), motor_torque_nm=0.0, battery_current_a=0.0,
    )  # fmt: skip
    return est, m, nominal_cornering_stiffness(car)


@pytest.mark.parametrize("mu_road", [0.4, 0.6, 0.8])
def test_friction_estimate_finds_the_road_from_a_turn_near_its_limit(mu_road):
    est, m, stiffness = _turn(mu_road)
    for _ in range(30):
        est.update(m, stiffness, 0.1)
    assert est.mu == pytest.approx(mu_road, abs=0.03)
    assert est.observations > 0


def test_friction_estimate_keeps_the_assumed_mu_in_the_linear_range_and_recovers():
    est, gentle, stiffness = _turn(1.0, share=0.3)
    for _ in range(30):
        est.update(gentle, stiffness, 0.1)
    assert est.mu == 1.0 and est.observations == 0  # no evidence in the linear range
    low, m_low, _ = _turn(0.5)
    for _ in range(30):
        low.update(m_low, stiffness, 0.1)
    assert low.mu_for_planning == pytest.approx(0.5, abs=0.03)
    for _ in range(200):  # 20 s on the straight: back toward the assumed mu by 1 - 1/e
        low.update(dataclasses.replace(gentle, alpha_front_rad=0.0, alpha_rear_rad=0.0), stiffness, 0.1)
    assert 0.75 < low.mu < 0.9


def test_a_planning_memory_keeps_the_low_the_road_has_shown_while_the_estimate_recovers():
    _, gentle, stiffness = _turn(1.0, share=0.3)
    straight = dataclasses.replace(gentle, alpha_front_rad=0.0, alpha_rear_rad=0.0)
    plans = {}
    for memory in (0.0, 300.0):
        est, m_low, _ = _turn(0.5)
        est.memory_s = memory
        est.reset()
        for _ in range(30):
            est.update(m_low, stiffness, 0.1)
        for _ in range(300):  # 30 s on the straight
            est.update(straight, stiffness, 0.1)
        assert 0.85 < est.mu < 0.92  # the estimate itself recovers alike, past the plan margin
        plans[memory] = est.mu_for_planning
    assert plans[0.0] == 1.0  # back within the plan margin: the assumed road
    assert plans[300.0] == pytest.approx(0.5 + 0.5 * (1 - math.exp(-30 / 300)), abs=0.04)


def test_the_planning_memory_is_on_for_every_controller_and_one_setting_turns_it_off():
    from avctl.api import load_config
    from avctl.control.factory import friction_estimator

    assert load_config().friction.planning_memory_s == 300.0
    assert friction_estimator(load_config()).memory_s == 300.0
    assert friction_estimator(load_config(overrides=["friction.planning_memory_s=0"])).memory_s == 0.0
    with pytest.raises(Exception, match="planning_memory_s"):
        load_config(overrides=["friction.planning_memory_s=-1"])


def _bend_entry(mu_road, share_max, stiffness_scale=1.0, steps=30):
    """The measurements of the nominal car entering a left bend on a road of mu_road, its lateral
    acceleration ramping up to ``share_max`` of the grip over ``steps`` steps; its tyres are the
    nominal ones with the slip scaled by ``stiffness_scale`` (a stiffer or softer tyre)."""
    from avctl.control.estimation import FrictionEstimator, axle_lateral_force
    from avctl.vehicle.params import load_vehicle
    from avctl.vehicle.plant import Measurement

    car = load_vehicle()
    est = FrictionEstimator(1.0, car)
    front_share = car.cg_to_rear_axle_m / car.wheelbase_m

    def slip_for(force, fz_l, fz_r):
        lo, hi = 0.0, 0.5
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = axle_lateral_force(stiffness_scale * mid, fz_l, fz_r, mu_road, est.kernel) < force
            lo, hi = (mid, hi) if below else (lo, mid)
        return lo

    out = []
    for i in range(steps):
        ay = share_max * (i + 1) / steps * mu_road * 9.81
        (fl, fr), (rl, rr) = est.wheel_loads(0.0, ay)
        ff, fr_ = car.mass_kg * ay * front_share, car.mass_kg * ay * (1 - front_share)
        out.append(
            Measurement(
                t=0.1 * i, x_m=0.0, y_m=0.0, psi_rad=0.0, vx_mps=15.0, vy_mps=0.0, r_rad_s=ay / 15.0, ax_mps2=0.0,
                ay_mps2=ay, delta_rad=0.0, fy_front_n=ff, fy_rear_n=fr_, alpha_front_rad=slip_for(ff, fl, fr),
                alpha_rear_rad=slip_for(fr_, rl, rr), motor_torque_nm=0.0, battery_current_a=0.0,
            )
        )  # fmt: skip
    return car, out


def _estimate_after(car, measurements, observation, sensor_noise=(0.0, 0.0)):
    from avctl.control.estimation import FrictionEstimator, FrictionSettings
    from avctl.vehicle.tire import nominal_cornering_stiffness

    settings = FrictionSettings(observation=observation)
    steps = round(settings.curve_window_s / 0.1) if observation == "curve" else 0
    est = FrictionEstimator(1.0, car, settings, curve_steps=steps, sensor_noise=sensor_noise)
    for m in measurements:
        est.update(m, nominal_cornering_stiffness(car), 0.1)
    return est


def test_the_slip_curve_tells_a_slippery_road_from_a_bend_well_inside_its_grip():
    # Up to half the grip of a 0.6 road: each sample alone is in the nominal tyre's linear range
    # on the assumed dry road (the point observation sees nothing), the curve's bend tells the road.
    car, entry = _bend_entry(0.6, 0.5)
    point = _estimate_after(car, entry, "point")
    assert point.mu == 1.0 and point.observations == 0
    curve = _estimate_after(car, entry, "curve")
    assert curve.observations > 0
    assert curve.mu == pytest.approx(0.6, abs=0.05)


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_the_slip_curve_takes_a_softer_or_stiffer_tyre_for_what_it_is(scale):
    # The same bend on a dry road, on tyres 20 % softer or stiffer than the data sheet: the curve
    # is the nominal one scaled, so the fit finds the scale and keeps the road dry.
    car, entry = _bend_entry(1.0, 0.6, stiffness_scale=scale)
    est = _estimate_after(car, entry, "curve")
    assert est.mu > 0.95
    assert est.curves is not None and est.curves[1].k == pytest.approx(scale, rel=0.03)


def test_the_slip_curve_waits_for_stronger_evidence_under_sensor_noise():
    # With the plant's sensor noise declared (50 N, 0.5 mrad), the mild bend's evidence is too weak
    # to count; near the limit it counts.
    car, mild = _bend_entry(0.6, 0.45)
    assert _estimate_after(car, mild, "curve", sensor_noise=(50.0, 0.0005)).observations == 0
    _, sharp = _bend_entry(0.6, 0.9)
    est = _estimate_after(car, sharp, "curve", sensor_noise=(50.0, 0.0005))
    assert est.observations > 0 and est.mu == pytest.approx(0.6, abs=0.05)


@pytest.mark.parametrize(("mu_road", "expected"), [(1.0, 1.0), (0.6, 0.6)])
def test_the_slip_curve_reads_a_tight_slow_turn_by_each_wheels_slip(mu_road, expected):
    # The S-bend's 10 m radii at 6 m/s: the inner front wheel's slip is near zero, the outer's
    # twice the mean; taken at the mean slip, the dry road's forces read as mu 0.72.
    result = avctl.simulate("s-bend", controller="joint-mpc", overrides=[f"scenario.mu={mu_road}"])
    assert result.status == "ok"
    assert result.trace["mu_hat"].min() == pytest.approx(expected, abs=0.03)


@pytest.mark.parametrize(("evidence_min", "false_lows_at_least", "false_lows_at_most"), [(16.0, 0, 0), (1e-9, 10, 40)])
def test_under_sensor_noise_the_slip_curve_does_not_take_a_dry_road_for_a_wet_one(
    evidence_min, false_lows_at_least, false_lows_at_most
):
    # Three bends at 35 % of a dry road's grip under the plant's sensor noise (50 N, 0.5 mrad), 40
    # seeds. Near the linear range a low mu and a stiffer tyre explain noisy samples almost alike,
    # and the fit's covariance calls the low mu sure; the likelihood ratio against the planning
    # threshold does not (without it, most seeds read the road as 0.6-0.8).
    from avctl.control.estimation import FrictionEstimator, FrictionSettings
    from avctl.vehicle.tire import nominal_cornering_stiffness

    car, entry = _bend_entry(1.0, 0.35)
    stiffness = nominal_cornering_stiffness(car)
    false_lows = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        settings = FrictionSettings(observation="curve", curve_evidence_min=evidence_min)
        est = FrictionEstimator(1.0, car, settings, curve_steps=30, sensor_noise=(50.0, 0.0005))
        for m in entry * 3:
            force, slip = rng.normal(0, 50.0, 2), rng.normal(0, 0.0005, 2)
            noisy = dataclasses.replace(
                m, fy_front_n=m.fy_front_n + force[0], fy_rear_n=m.fy_rear_n + force[1],
                alpha_front_rad=m.alpha_front_rad + slip[0], alpha_rear_rad=m.alpha_rear_rad + slip[1],
            )  # fmt: skip
            est.update(noisy, stiffness, 0.1)
        false_lows += est.mu_for_planning < 1.0
    assert false_lows_at_least <= false_lows <= false_lows_at_most


def test_fit_slip_curve_recovers_the_stiffness_scale_and_the_road():
    from avctl.control.estimation import FrictionSettings, axle_lateral_force, fit_slip_curve
    from avctl.vehicle.dynamics import kernel_params
    from avctl.vehicle.params import load_vehicle

    params = kernel_params(load_vehicle())
    alpha = np.linspace(0.004, 0.03, 20)
    force = np.array([axle_lateral_force(0.9 * a, 3500.0, 4500.0, 0.7, params) for a in alpha])
    samples = np.vstack(
        [alpha, np.zeros(20), force, np.full(20, 3500.0), np.full(20, 4500.0), np.zeros(20), np.full(20, 15.0)]
    )
    k, mu, sd, _chi2, _n = fit_slip_curve(samples, 1.0, 1.0, 0.1, 1.0, params)
    assert k == pytest.approx(0.9, rel=1e-3) and mu == pytest.approx(0.7, rel=1e-3)
    assert sd < FrictionSettings().curve_sd_max  # sure enough to count
    samples[6, 10:] = 0.0  # empty slots count for nothing
    assert fit_slip_curve(samples, 1.0, 1.0, 0.1, 1.0, params)[1] == pytest.approx(0.7, rel=1e-3)


def test_the_slip_curve_is_on_for_every_controller_and_one_setting_turns_it_off():
    from avctl.api import load_config
    from avctl.control.factory import friction_estimator

    cfg = load_config()
    assert cfg.friction.observation == "curve"
    assert friction_estimator(cfg).curves[0].samples.shape == (7, 30)
    assert friction_estimator(load_config(overrides=["friction.observation='point'"])).curves is None
    cfg = load_config(overrides=["plant.noise=true"])
    est = friction_estimator(cfg)
    assert est.curves is not None and est.sensor_noise == (cfg.plant.noise_force_n, cfg.plant.noise_slip_rad)
    with pytest.raises(Exception, match="observation"):
        load_config(overrides=["friction.observation='both'"])


def test_friction_estimate_is_not_fooled_by_traction():
    # Accelerating at 1.5 m/s^2 (front drive) in a turn at 80 % of the grip: the front tyres need
    # more slip for their side force, but the road is the same; the friction ellipse gives back
    # about its mu, where the pure lateral reading would take the road for slipperier.
    est, m_drive, stiffness = _turn(0.6, share=0.8, ax=1.5)
    for _ in range(30):
        est.update(m_drive, stiffness, 0.1)
    assert est.mu == pytest.approx(0.6, abs=0.06)


def test_the_friction_estimates_wheel_loads_are_the_quasi_static_transfer():
    """Braking at 3 m/s^2 in a left turn at 4 m/s^2: the front axle gains m h a_x / L, and each
    axle's outer (right) wheel its roll share of m h a_y over the track; the plant's own model of
    the same car agrees."""
    import numpy as np

    from avctl.control.estimation import FrictionEstimator
    from avctl.vehicle import load_vehicle
    from avctl.vehicle.dynamics import N_STATES, State, kernel_params, wheel_loads
    from avctl.vehicle.params import GRAVITY_MPS2

    car = load_vehicle("paper_sedan")
    est = FrictionEstimator(1.0, car)
    (fl, fr), (rl, rr) = est.wheel_loads(-3.0, 4.0)
    m, h, wb = car.mass_kg, car.cg_height_m, car.wheelbase_m
    front = m * GRAVITY_MPS2 * car.cg_to_rear_axle_m / wb + m * h * 3.0 / wb
    d_front = m * 4.0 * h * car.roll_stiffness_front_share / car.track_front_m
    assert (fl, fr) == pytest.approx((0.5 * front - d_front, 0.5 * front + d_front), rel=1e-12)
    d_rear = m * 4.0 * h * (1 - car.roll_stiffness_front_share) / car.track_rear_m
    assert rr - rl == pytest.approx(2 * d_rear, rel=1e-12)
    assert fl + fr + rl + rr == pytest.approx(m * GRAVITY_MPS2, rel=1e-12)
    x = np.zeros(N_STATES)
    x[State.AX_LT], x[State.AY_LT] = -3.0, 4.0
    assert wheel_loads(x, m * GRAVITY_MPS2, kernel_params(car)) == pytest.approx((fl, fr, rl, rr), rel=1e-9)


def _speeding_up(car, mass_kg, ax, v=15.0, ay=0.0, torque_scale=1.0):
    """The measurement of a car of ``mass_kg`` speeding up at ``ax`` on a flat road in still air:
    the motor's torque is what its drive needs, ``m (a_x + c_rr g) + drag``, and what spins the four
    wheels up, ``4 I_w a_x / r_w^2``."""
    from avctl.vehicle.params import GRAVITY_MPS2
    from avctl.vehicle.plant import Measurement

    drag = 0.5 * car.air_density_kgm3 * car.drag_coefficient * car.frontal_area_m2 * v * v
    wheels = 4.0 * car.wheel_inertia_kgm2 / car.wheel_radius_m**2 * ax
    drive = mass_kg * (ax + car.rolling_resistance_coefficient * GRAVITY_MPS2) + drag + wheels
    return Measurement(
        t=0.0, x_m=0.0, y_m=0.0, psi_rad=0.0, vx_mps=v, vy_mps=0.0, r_rad_s=ay / v, ax_mps2=ax, ay_mps2=ay,
        delta_rad=0.0, fy_front_n=0.0, fy_rear_n=0.0, alpha_front_rad=0.0, alpha_rear_rad=0.0,
        motor_torque_nm=torque_scale * drive * car.wheel_radius_m / car.gear_ratio, battery_current_a=0.0,
    )  # fmt: skip


def test_the_mass_estimate_reads_a_car_heavier_than_declared_from_its_drive():
    """Speeding up on a straight, the drive less the drag is m (a_x + c_rr g): the estimate leaves
    the declared mass for the car's own. Turning, braking (the motor's torque below zero), coasting
    gently and a missing torque teach it nothing."""
    from avctl.control.estimation import MASS_RANGE, MassEstimate
    from avctl.vehicle.params import load_vehicle

    car = load_vehicle()
    heavy = 1.3 * car.mass_kg
    est = MassEstimate(car)
    for m in (
        _speeding_up(car, heavy, 1.5, ay=2.0),  # turning
        _speeding_up(car, heavy, 1.5, torque_scale=-1.0),  # braking by the motor
        _speeding_up(car, heavy, 0.2),  # too gentle to tell the mass from the wind
        dataclasses.replace(_speeding_up(car, heavy, 1.5), motor_torque_nm=math.nan),
    ):
        assert est.update(m) == car.mass_kg
    for i in range(400):  # 40 s of speeding up: the declared mass's prior has all but gone
        est.update(_speeding_up(car, heavy, 0.5 + 0.005 * i, v=8.0 + 0.05 * i))
    assert est.mass_kg == pytest.approx(heavy, rel=0.01)
    for _ in range(100):
        est.update(_speeding_up(car, 5.0 * car.mass_kg, 1.0))
    assert est.mass_kg == pytest.approx(MASS_RANGE[1] * car.mass_kg)  # bounded


def test_the_mass_estimate_reads_the_declared_car_on_the_simulator():
    """On the simulator (its motor, wheels with their spin inertia, tyres that slip, a road load),
    the declared car speeding up in still air on the flat: the estimate stays on the declared
    mass (within 0.5 %; before the wheels' inertia was taken out, it read 1.8 % heavy), and on a car
    30 % heavier than declared reads that one (within 1.5 %: the declared mass's prior still
    weighs in after the 66 samples of the run's three starts)."""

    from avctl.control.estimation import MassEstimate
    from avctl.vehicle.params import load_vehicle

    car = load_vehicle()
    for scale, tolerance in ((1.0, 0.005), (1.3, 0.015)):
        result = avctl.simulate("straight", overrides=[f"vehicle.mass_kg={scale * car.mass_kg:.6g}"])
        est = MassEstimate(car)
        learned = 0
        for row in result.trace.itertuples():
            before = est.mass_kg
            est.update(SimpleNamespace(motor_torque_nm=row.motor_torque_nm, ax_mps2=row.ax_mps2, ay_mps2=row.ay_mps2,
                                       vx_mps=row.vx_mps))  # fmt: skip
            learned += est.mass_kg != before
        assert learned > 20  # the speed steps' starts teach it
        assert est.mass_kg == pytest.approx(scale * car.mass_kg, rel=tolerance)


def test_the_friction_estimates_loads_are_of_the_estimated_mass():
    """The loads the tyres' forces are divided by sum to the estimated mass's weight (the declared
    one's with ``friction.estimate_mass = false``), so a heavier car's forces read the same road."""
    from avctl.control.estimation import FrictionEstimator
    from avctl.settings.control import FrictionSettings
    from avctl.vehicle.params import GRAVITY_MPS2, load_vehicle

    car = load_vehicle()
    heavy = 1.3 * car.mass_kg
    learning, declared = FrictionEstimator(1.0, car), FrictionEstimator(1.0, car, FrictionSettings(estimate_mass=False))
    stiffness = (1.0e5, 1.0e5)
    for i in range(400):
        m = _speeding_up(car, heavy, 0.6 + 0.004 * i)
        learning.update(m, stiffness, 0.1)
        declared.update(m, stiffness, 0.1)
    loads = [sum(axle) for axle in learning.wheel_loads(0.0, 3.0)]
    assert sum(loads) == pytest.approx(heavy * GRAVITY_MPS2, rel=0.01)
    assert sum(sum(axle) for axle in declared.wheel_loads(0.0, 3.0)) == pytest.approx(car.mass_kg * GRAVITY_MPS2)
    assert learning.longitudinal_forces(1.0)[0] == pytest.approx(heavy, rel=0.01)  # front-driven
