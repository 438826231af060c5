"""The longitudinal tuning model against the full plant, and the swarm objective."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.control.pid import PIDSettings
from avctl.control.speed_planner import SpeedPlanner
from avctl.road.library import load_scenario
from avctl.sim.loop import run
from avctl.tuning.pid_tuning import SpeedObjective, TuningSettings, speed_profile, tune_pid
from avctl.vehicle import load_vehicle


@pytest.fixture(scope="module")
def straight_objective():
    sc = load_scenario("straight")
    return sc, SpeedObjective(load_vehicle(), speed_profile(sc, SpeedPlanner(sc), 0.1), PIDSettings(), 0.1)


def test_tuning_model_predicts_the_full_plants_speed_error(straight_objective):
    """The simpler model (rigid wheels, no lateral) must rank gains as the plant does."""
    _, objective = straight_objective
    gains = np.array([[5.52, 0.0547, 0.469], [1.0, 0.02, 0.2], [0.3, 0.001, 0.1]])
    model = objective(gains)
    plant = np.array(
        [
            run("straight", "e-mpc", overrides=[f"pid.kp={k}", f"pid.ki={i}", f"pid.kd={d}"]).metrics["speed_mse_mps2"]
            for k, i, d in gains
        ]
    )
    assert list(np.argsort(model)) == list(np.argsort(plant))
    np.testing.assert_allclose(model, plant, rtol=0.35)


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
