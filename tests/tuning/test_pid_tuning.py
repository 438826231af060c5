"""The longitudinal tuning model against the full plant, and the swarm objective."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.control.pid import PIDSettings
from avctl.control.speed_planner import SpeedPlanner
from avctl.road.library import load_scenario
from avctl.sim.loop import run
from avctl.tuning.pid_tuning import (
    DISTANCE_M,
    ENERGY_WH,
    JERK_RMS,
    REVERSALS,
    SPEED_MSE,
    SpeedObjective,
    TuningSettings,
    speed_profile,
    tune_pid,
)
from avctl.vehicle import load_vehicle


def objective_for(mode: str, kind: str = "mse"):
    sc = load_scenario("straight")
    pid = PIDSettings(mode=mode)
    car = load_vehicle()
    profile = speed_profile(sc, SpeedPlanner(sc), 0.1, 1.0, pid.preview_s(car), pid.ff_filter_s)
    return SpeedObjective(car, profile, pid, 0.1, kind=kind)


@pytest.fixture(scope="module")
def straight_objective():
    return None, objective_for("paper")


GAINS = {
    "paper": np.array([[5.52, 0.0547, 0.469], [1.0, 0.02, 0.2], [0.3, 0.001, 0.1]]),
    "production": np.array([[2.49, 0.05, 1.57], [0.8, 0.3, 0.2], [0.2, 0.05, 0.0]]),
}


@pytest.mark.parametrize("mode", ["paper", "production"])
def test_tuning_model_predicts_the_full_plants_outcomes(mode):
    """The simpler model (rigid wheels, no lateral) must rank gains as the plant does, and predict
    its speed error, jerk, pedal reversals and energy."""
    objective = objective_for(mode)
    gains = GAINS[mode]
    model = objective.outcomes(gains)
    runs = [
        run("straight", "e-mpc", overrides=[f"pid.mode={mode}", f"pid.kp={k}", f"pid.ki={i}", f"pid.kd={d}"]).metrics
        for k, i, d in gains
    ]
    plant_mse = np.array([m["speed_mse_mps2"] for m in runs])
    assert list(np.argsort(model[:, SPEED_MSE])) == list(np.argsort(plant_mse))
    np.testing.assert_allclose(model[:, SPEED_MSE], plant_mse, rtol=0.35)
    np.testing.assert_allclose(model[:, JERK_RMS], [m["longitudinal_jerk_rms_mps3"] for m in runs], rtol=0.25)
    np.testing.assert_allclose(model[:, ENERGY_WH], [m["energy_wh"] for m in runs], rtol=0.15)
    np.testing.assert_allclose(model[:, REVERSALS], [m["pedal_reversals"] for m in runs], atol=2)


def test_comfort_objective_weighs_each_outcome():
    objective = objective_for("production", "comfort")
    out = objective.outcomes(GAINS["production"][:1])
    w = objective.weights
    minutes = objective.duration_s / 60
    km = out[0, DISTANCE_M] / 1000
    expected = (
        out[0, SPEED_MSE] / w.mse_scale_mps2
        + (out[0, JERK_RMS] / w.jerk_scale_mps3) ** 2
        + w.reversal_weight_per_min * out[0, REVERSALS] / minutes
        + out[0, ENERGY_WH] / km / w.energy_scale_wh_per_km
    )
    assert objective(GAINS["production"][:1])[0] == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="objective"):
        objective_for("production", "speed")


def test_comfort_tuning_trades_speed_error_for_smooth_pedals():
    # Tuned for the speed error alone, the paper mode buys the last mm/s with pedal chatter; the
    # production law tuned on the comfort objective jerks less and reverses less.
    paper = objective_for("paper")
    prod = objective_for("production", "comfort")
    best_paper = tune_pid(paper, TuningSettings.for_mode("paper"), np.random.default_rng(0)).best_x
    best_prod = tune_pid(prod, TuningSettings.for_mode("production"), np.random.default_rng(0)).best_x
    a, b = paper.outcomes(best_paper)[0], prod.outcomes(best_prod)[0]
    assert b[JERK_RMS] < 0.7 * a[JERK_RMS]
    assert b[REVERSALS] <= a[REVERSALS]


def test_swarm_is_evaluated_row_by_row(straight_objective):
    _, objective = straight_objective
    gains = np.array([[5.52, 0.0547, 0.469], [1.0, 0.02, 0.2]])
    batch = objective(gains)
    single = [objective(g[None, :])[0] for g in gains]
    np.testing.assert_allclose(batch, single, rtol=0, atol=0)


def test_tuning_beats_the_lower_corner_of_the_box(straight_objective):
    _, objective = straight_objective
    settings = TuningSettings()
    result = tune_pid(objective, settings, np.random.default_rng(0))
    assert result.best_cost < objective(settings.bounds[:, 0][None, :])[0] / 5
    assert np.all(result.best_x >= settings.bounds[:, 0]) and np.all(result.best_x <= settings.bounds[:, 1])
    assert result.evaluations == 20 * 26
