"""The swarm optimisers on standard functions, and eq. 18-19's schedules."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.tuning.pso import PSOSettings, acceleration_steps, inertia_weight, minimize


def sphere(x):
    return np.sum((x - 1.5) ** 2, axis=1)


def rosenbrock(x):
    return np.sum(100 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1 - x[:, :-1]) ** 2, axis=1)


def rastrigin(x):
    return 10 * x.shape[1] + np.sum(x**2 - 10 * np.cos(2 * np.pi * x), axis=1)


BOX = np.array([[-5.0, 5.0]] * 3)


@pytest.mark.parametrize("variant", ["improved", "standard"])
def test_sphere_minimum(variant):
    r = minimize(sphere, BOX, np.random.default_rng(0), PSOSettings(n_particles=20, generations=60), variant)
    np.testing.assert_allclose(r.best_x, 1.5, atol=1e-2)
    assert r.best_cost < 1e-4
    assert r.evaluations == 20 * 61
    # The history records the search: it starts at the initial swarm's best, which is far from the
    # minimum, ends at the reported best, and improved in the later half too (not all at once).
    assert len(r.best_history) == 61 and r.best_history[-1] == r.best_cost
    assert r.best_history[0] > 1e3 * r.best_cost
    assert r.best_history[30] > r.best_history[-1]


@pytest.mark.parametrize(("variant", "x_tol", "cost_tol"), [("standard", 0.2, 2e-2), ("improved", 0.25, 3e-2)])
def test_rosenbrock_minimum(variant, x_tol, cost_tol):
    # The improved PSO's inertia reaches w_min within a tenth of the run (eq. 18 with lambda1 = 30),
    # so it creeps along Rosenbrock's curved valley: measured 0.006-0.02 at 40 x 300 over 4 seeds.
    r = minimize(rosenbrock, BOX, np.random.default_rng(1), PSOSettings(n_particles=40, generations=300), variant)
    np.testing.assert_allclose(r.best_x, 1.0, atol=x_tol)
    assert r.best_cost < cost_tol


def test_rastrigin_global_minimum_with_improved_pso():
    s = PSOSettings(n_particles=40, generations=150)
    hits = [minimize(rastrigin, BOX, np.random.default_rng(seed), s, "improved").best_cost < 1e-3 for seed in range(5)]
    assert sum(hits) >= 4  # multimodal: (nearly) every seed finds the global minimum at 0


def test_particles_stay_in_the_box():
    seen = []

    def obj(x):
        seen.append(x.copy())
        return np.sum(x, axis=1)  # pushes every particle against the lower face

    minimize(obj, BOX, np.random.default_rng(2), PSOSettings(generations=20))
    allx = np.concatenate(seen)
    assert np.all(allx >= -5.0) and np.all(allx <= 5.0)


def test_eq18_inertia_with_both_constant_sets():
    code = PSOSettings(lambda1=30.0, lambda2=3.0)
    table = PSOSettings(lambda1=3.0, lambda2=30.0)
    assert inertia_weight(0, 25, code) == pytest.approx(0.1 + np.e / 3)
    assert inertia_weight(25, 25, code) == pytest.approx(0.1, abs=1e-6)
    # Table II's constants keep w within 0.10 .. 0.19 (PAPER.md).
    ws = [inertia_weight(g, 25, table) for g in range(26)]
    assert 0.1 < min(ws) and max(ws) < 0.191


def test_eq19_stages():
    assert acceleration_steps(5, 25) == (0.085, -0.0425)
    assert acceleration_steps(10, 25) == (0.045, -0.09)
    assert acceleration_steps(20, 25) == (-0.025, 0.05)
    assert acceleration_steps(25, 25) == (-0.0025, 0.0025)


def test_classes_wrap_the_two_variants():
    from avctl.tuning.pso import ImprovedPSO, StandardPSO

    a = ImprovedPSO().minimize(sphere, BOX, np.random.default_rng(3))
    b = minimize(sphere, BOX, np.random.default_rng(3), PSOSettings(), "improved")
    np.testing.assert_array_equal(a.best_x, b.best_x)
    c = StandardPSO().minimize(sphere, BOX, np.random.default_rng(3))
    assert not np.array_equal(a.best_x, c.best_x)
