"""PID tuning: the improved PSO against standard PSO, pyswarms, differential evolution and CMA-ES.

Two objectives on the paper's lane-change speed profile, at equal evaluations (a swarm of 20 over 25
generations plus the initial swarm: 520) and 20 seeds each:
* ``mse``: the paper's objective (speed MSE) with the paper's PID, as the paper tuned it;
* ``comfort``: the default (speed error, jerk, reversals, energy) with the production pedal logic.
Also eq. 18 with Table II's constants (lambda1 = 3, lambda2 = 30) against the authors' code's (30, 3).
Last line: JSON with, per objective, the median and IQR of each optimiser's best cost,
``default_optimizer`` and ``median_objective`` (the comfort objective's medians, keyed by optimiser),
``evaluations`` and ``tuning_wall_s`` (one improved-PSO run).
"""

from __future__ import annotations

import json
import time

import numpy as np

from avctl.control.factory import nominal_planner
from avctl.road.library import load_scenario
from avctl.settings.run import load_run_config
from avctl.tuning.pid_tuning import SpeedObjective, TuningSettings, speed_profile
from avctl.tuning.pso import PSOSettings, minimize

SEEDS = range(20)
DEFAULT = "improved-pso"


def stats(values: list[float]) -> tuple[float, float]:
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return float(med), float(q3 - q1)


def objective_for(mode: str, kind: str) -> tuple[SpeedObjective, np.ndarray]:
    cfg = load_run_config(overrides=[f"pid.mode={mode}"], scenario_name="paper-lane-change")
    sc = load_scenario("paper-lane-change")
    car = cfg.nominal.vehicle
    ts = cfg.sim.sample_time_s
    profile = speed_profile(
        sc, nominal_planner(sc, cfg), ts, cfg.nominal.mu, cfg.pid.preview_s(car), cfg.pid.ff_filter_s
    )
    return SpeedObjective(car, profile, cfg.pid, ts, kind=kind), TuningSettings.for_mode(mode).bounds


def compare(objective: SpeedObjective, bounds: np.ndarray, wall: list[float]) -> dict[str, list[float]]:
    """Each optimiser's best cost over the seeds, at the improved PSO's budget of evaluations."""
    import cma
    import pyswarms as ps
    from scipy.optimize import differential_evolution

    s = PSOSettings()
    evaluations = s.n_particles * (s.generations + 1)
    scalar = lambda x: float(objective(np.asarray(x)[None, :])[0])  # noqa: E731
    names = ("improved-pso", "improved-pso-table2", "pso", "pyswarms", "de", "cma-es")
    out: dict[str, list[float]] = {k: [] for k in names}
    lo, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    for seed in SEEDS:
        t0 = time.perf_counter()
        out["improved-pso"].append(minimize(objective, bounds, np.random.default_rng(seed), s, "improved").best_cost)
        wall.append(time.perf_counter() - t0)
        table2 = PSOSettings(lambda1=3.0, lambda2=30.0)
        out["improved-pso-table2"].append(
            minimize(objective, bounds, np.random.default_rng(seed), table2, "improved").best_cost
        )
        out["pso"].append(minimize(objective, bounds, np.random.default_rng(seed), s, "standard").best_cost)
        np.random.seed(seed)  # noqa: NPY002 - pyswarms draws from numpy's global generator
        opt = ps.single.GlobalBestPSO(
            n_particles=s.n_particles,
            dimensions=3,
            options={"c1": 1.49618, "c2": 1.49618, "w": 0.7298},
            bounds=(bounds[:, 0], bounds[:, 1]),
        )
        cost, _ = opt.optimize(objective, iters=s.generations + 1, verbose=False)
        out["pyswarms"].append(float(cost))
        # DE: popsize 7 x 3 dims = 21 per generation; maxiter so the total stays near 520.
        de = differential_evolution(
            scalar, bounds, popsize=7, maxiter=23, tol=0, seed=seed, polish=False, init="latinhypercube"
        )
        assert de.nfev <= evaluations + 21, de.nfev
        out["de"].append(float(de.fun))
        # CMA-ES in the box scaled to [0, 1]^3, started at its centre, stopped at the same budget.
        es = cma.CMAEvolutionStrategy(
            [0.5] * 3, 0.3, {"bounds": [0, 1], "maxfevals": evaluations, "seed": seed + 1, "verbose": -9}
        )
        es.optimize(lambda z: scalar(lo + span * np.asarray(z)))
        out["cma-es"].append(float(es.result.fbest))
    return out


def main() -> None:
    wall: list[float] = []
    result: dict = {}
    medians: dict[str, float] = {}
    for mode, kind in (("paper", "mse"), ("production", "comfort")):
        objective, bounds = objective_for(mode, kind)
        objective(bounds[:, 0][None, :])  # compile
        costs = compare(objective, bounds, wall)
        for name, values in costs.items():
            med, iqr = stats(values)
            result[f"{kind}_{name}_median"], result[f"{kind}_{name}_iqr"] = med, iqr
            if kind == "comfort":
                medians[name] = med
    s = PSOSettings()
    result["default_optimizer"] = DEFAULT
    result["median_objective"] = medians
    best = min(medians.values())
    # "Within noise": the default's median within half the smallest IQR of the best peer.
    result["default_is_best_within_noise"] = bool(
        medians[DEFAULT] <= best + 0.5 * min(result[f"comfort_{k}_iqr"] for k, v in medians.items() if v == best)
    )
    result["evaluations"] = s.n_particles * (s.generations + 1)
    result["tuning_wall_s"] = float(np.median(wall))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
