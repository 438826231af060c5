"""``avctl tune-pid``: swarm-tune the speed PID on a scenario and write what a user needs."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from avctl.config import dumps_toml
from avctl.control.coordinator import CoordinatedController
from avctl.sim.loop import scenario_for, simulate
from avctl.sim.run_config import load_run_config
from avctl.tuning.pid_tuning import SpeedObjective, TuningSettings, speed_profile, tune_pid
from avctl.tuning.pso import PSOResult


def gains_toml(best: np.ndarray, scenario: str, optimizer: str, seed: int, cost: float) -> str:
    """A run-config fragment with the tuned gains, loadable by ``avctl run --config``."""
    header = (
        f"# PSO-tuned speed PID gains for {scenario}: {optimizer}, seed {seed}.\n"
        f"# Speed MSE on the tuning model: {cost:.6g} (m/s)^2. Reproduce: avctl tune-pid {scenario} "
        f"--optimizer {optimizer} --seed {seed}\n"
    )
    return header + dumps_toml(
        {"pid": {"kp": round(float(best[0]), 6), "ki": round(float(best[1]), 6), "kd": round(float(best[2]), 6)}}
    )


def convergence_figure(result: PSOResult, path: Path, title: str) -> None:
    from avctl.report.figures import plt

    fig, ax = plt.subplots(figsize=(7, 4))
    g = np.arange(len(result.best_history))
    ax.semilogy(g, result.best_history, "o-", label="best")
    ax.semilogy(g, np.clip(result.mean_history, 1e-9, None), ".--", label="swarm mean")
    ax.set_xlabel("generation")
    ax.set_ylabel("speed MSE [(m/s)^2]")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tune_and_write(
    scenario_name: str, optimizer: str, config_file: str | None, overrides: list[str], seed: int | None, out: Path
) -> dict[str, Any]:
    """Tune, write gains.toml, history.parquet, convergence.png and speed.png; return a summary."""
    cfg = load_run_config(config_file, overrides, scenario_name, None, seed)
    scenario = scenario_for(scenario_name, cfg)
    ts = cfg.sim.sample_time_s
    # Tuned offline on the controller's nominal car and assumed friction, as it plans.
    profile = speed_profile(scenario, CoordinatedController(scenario, cfg).planner, ts, cfg.nominal.mu)
    objective = SpeedObjective(cfg.nominal.vehicle, profile, cfg.pid, ts)
    settings = TuningSettings(optimizer=optimizer)
    rng = np.random.default_rng(cfg.run.seed)
    t0 = time.perf_counter()
    with Progress(
        TextColumn("[bold]tune-pid"),
        BarColumn(),
        TextColumn("gen {task.completed}/{task.total}"),
        TextColumn("best MSE {task.fields[best]:.5g}"),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task("pso", total=settings.pso.generations, best=float("nan"))
        result = tune_pid(
            objective, settings, rng, callback=lambda g, r: bar.update(task, completed=g, best=r.best_cost)
        )
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "gains.toml").write_text(gains_toml(result.best_x, scenario.name, optimizer, cfg.run.seed, result.best_cost))
    pd.DataFrame(
        {
            "generation": np.arange(len(result.best_history)),
            "best_mse": result.best_history,
            "mean_mse": result.mean_history,
        }
    ).to_parquet(out / "history.parquet", index=False)
    convergence_figure(result, out / "convergence.png", f"{scenario.name}: {optimizer} convergence")
    # The tuned gains on the full plant, closed loop with the lateral E-MPC.
    tuned = dataclasses.replace(
        cfg,
        pid=dataclasses.replace(
            cfg.pid, kp=float(result.best_x[0]), ki=float(result.best_x[1]), kd=float(result.best_x[2])
        ),
    )
    run = simulate(scenario, tuned)
    from avctl.report.figures import fig_speed, plt

    fig = fig_speed([run])
    fig.savefig(out / "speed.png", dpi=110)
    plt.close(fig)
    return {
        "scenario": scenario.name,
        "optimizer": optimizer,
        "seed": cfg.run.seed,
        "kp": float(result.best_x[0]),
        "ki": float(result.best_x[1]),
        "kd": float(result.best_x[2]),
        "tuning_model_mse": result.best_cost,
        "evaluations": result.evaluations,
        "tuning_wall_s": wall,
        "full_plant_speed_mse": run.metrics["speed_mse_mps2"],
        "full_plant_status": run.status,
    }
