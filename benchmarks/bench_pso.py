"""PID tuning: improved PSO vs standard PSO vs pyswarms vs scipy's differential evolution.

On the paper's lane-change speed profile, at equal evaluations (a swarm of 20 over 25 generations
plus the initial swarm: 520), over 10 seeds. Also eq. 18 with Table II's constants (lambda1 = 3,
lambda2 = 30) against the authors' code's (30, 3). Last line: JSON with the medians and IQRs of the
best speed MSE, `evaluations` and `tuning_wall_s` (one improved-PSO run).
Goals: the improved PSO's median no worse than any peer's; tuning_wall_s <= 5.
"""

from __future__ import annotations

import json
import time

import numpy as np

from avctl.control.speed_planner import SpeedPlanner
from avctl.road.library import load_scenario
from avctl.sim.run_config import load_run_config
from avctl.tuning.pid_tuning import SpeedObjective, TuningSettings, speed_profile
from avctl.tuning.pso import PSOSettings, minimize

SEEDS = range(10)


def stats(values: list[float]) -> tuple[float, float]:
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return float(med), float(q3 - q1)


def main() -> None:
    cfg = load_run_config(scenario_name="paper-lane-change")
    sc = load_scenario("paper-lane-change")
    profile = speed_profile(sc, SpeedPlanner(sc, cfg.planner), cfg.sim.sample_time_s)
    objective = SpeedObjective(cfg.vehicle, profile, cfg.pid, cfg.sim.sample_time_s)
    bounds = TuningSettings().bounds
    s = PSOSettings()
    evaluations = s.n_particles * (s.generations + 1)
    objective(bounds[:, 0][None, :])  # compile

    results: dict[str, list[float]] = {k: [] for k in ("improved", "improved_table2", "pso", "pyswarms", "de")}
    wall = []
    for seed in SEEDS:
        t0 = time.perf_counter()
        results["improved"].append(minimize(objective, bounds, np.random.default_rng(seed), s, "improved").best_cost)
        wall.append(time.perf_counter() - t0)
        table2 = PSOSettings(lambda1=3.0, lambda2=30.0)
        results["improved_table2"].append(
            minimize(objective, bounds, np.random.default_rng(seed), table2, "improved").best_cost
        )
        results["pso"].append(minimize(objective, bounds, np.random.default_rng(seed), s, "standard").best_cost)

    import pyswarms as ps
    from scipy.optimize import differential_evolution

    for seed in SEEDS:
        np.random.seed(seed)  # noqa: NPY002 - pyswarms draws from numpy's global generator
        opt = ps.single.GlobalBestPSO(
            n_particles=s.n_particles,
            dimensions=3,
            options={"c1": 1.49618, "c2": 1.49618, "w": 0.7298},
            bounds=(bounds[:, 0], bounds[:, 1]),
        )
        cost, _ = opt.optimize(objective, iters=s.generations + 1, verbose=False)
        results["pyswarms"].append(float(cost))
        # DE: popsize 7 x 3 dims = 21 per generation; maxiter so the total stays near 520.
        de = differential_evolution(
            lambda x: float(objective(x[None, :])[0]),
            bounds,
            popsize=7,
            maxiter=23,
            tol=0,
            seed=seed,
            polish=False,
            init="latinhypercube",
        )
        results["de"].append(float(de.fun))
        assert de.nfev <= evaluations + 21, de.nfev

    out = {}
    for key, name in (
        ("improved", "improved_pso"),
        ("improved_table2", "improved_pso_table2_lambdas"),
        ("pso", "pso"),
        ("pyswarms", "pyswarms"),
        ("de", "de"),
    ):
        med, iqr = stats(results[key])
        out[f"{name}_median_mse"], out[f"{name}_iqr_mse"] = med, iqr
    out["evaluations"] = evaluations
    out["tuning_wall_s"] = float(np.median(wall))
    out["improved_no_worse_than_peers"] = bool(
        out["improved_pso_median_mse"]
        <= min(out["pso_median_mse"], out["pyswarms_median_mse"], out["de_median_mse"]) * (1 + 1e-9)
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
