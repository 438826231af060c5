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
from avctl.control.factory import nominal_planner
from avctl.errors import ConfigError
from avctl.road.scenario import Scenario
from avctl.settings.run import RunConfig, load_run_config
from avctl.sim.loop import scenario_for, simulate
from avctl.tuning.pid_tuning import (
    DISTANCE_M,
    ENERGY_WH,
    JERK_RMS,
    REVERSALS,
    SPEED_MSE,
    SpeedObjective,
    SummedObjective,
    TuningSettings,
    speed_profile,
    tune_pid,
)
from avctl.tuning.pso import PSOResult


def gains_toml(
    best: np.ndarray, scenario: str, optimizer: str, seed: int, cost: float, mode: str, objective: str
) -> str:
    """A run-config fragment with the tuned gains, loadable by ``avctl run --config``
    (``scenario``: the scenario names, space-separated when several were tuned on at once)."""
    header = (
        f"# PSO-tuned speed PID gains ({mode} mode) for {scenario}: {optimizer}, seed {seed}.\n"
        f"# {objective} objective on the tuning model: {cost:.6g}. Reproduce: avctl tune-pid {scenario} "
        f"--optimizer {optimizer} --objective {objective} --seed {seed} --set pid.mode={mode}\n"
    )
    gains = {
        "mode": mode,
        "kp": round(float(best[0]), 6),
        "ki": round(float(best[1]), 6),
        "kd": round(float(best[2]), 6),
    }
    return header + dumps_toml({"pid": gains})


def convergence_figure(result: PSOResult, path: Path, title: str, label: str) -> None:
    from avctl.report.canvas import subplots

    fig, ax = subplots(figsize=(7, 4))
    g = np.arange(len(result.best_history))
    ax.semilogy(g, result.best_history, "o-", label="best")
    ax.semilogy(g, np.clip(result.mean_history, 1e-9, None), ".--", label="swarm mean")
    ax.set_xlabel("generation")
    ax.set_ylabel(label)
    ax.set_title(title)
    ax.legend()
    fig.savefig(path, dpi=110)


def _objective(scenario: Scenario, cfg: RunConfig, objective: str) -> SpeedObjective:
    """The tuning objective on the scenario's planned speed, for the configuration's PID mode.
    Tuned offline on the controller's nominal car and assumed friction, as it plans."""
    ts = cfg.sim.sample_time_s
    car = cfg.nominal.vehicle
    planner = nominal_planner(scenario, cfg)
    profile = speed_profile(scenario, planner, ts, cfg.nominal.mu, cfg.pid.preview_s(car), cfg.pid.ff_filter_s)
    return SpeedObjective(car, profile, cfg.pid, ts, kind=objective)


def tune_and_write(
    scenario_names: str | list[str],
    optimizer: str,
    config_file: str | None,
    overrides: list[str],
    seed: int | None,
    out: Path,
    objective: str = "comfort",
    pareto: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Tune, write gains.toml, history.parquet, convergence.png and speed.png (and, with
    ``pareto``, pareto.csv and pareto.png); return a summary. ``progress``: a bar on the console.
    Several scenarios are tuned on at once (the sum of their objectives: one set of gains for all);
    the summary and the speed figures (``speed-NAME.png``) then come per scenario."""
    names = [scenario_names] if isinstance(scenario_names, str) else list(scenario_names)
    if pareto and len(names) > 1:
        raise ConfigError("--pareto takes one scenario")
    cfgs = [load_run_config(config_file, overrides, name, None, seed) for name in names]
    cfg = cfgs[0]
    scenarios = [scenario_for(name, c) for name, c in zip(names, cfgs, strict=True)]
    settings = TuningSettings.for_mode(cfg.pid.mode, optimizer=optimizer, objective=objective)
    if pareto:
        check_pareto_available()
    parts = [_objective(sc, c, objective) for sc, c in zip(scenarios, cfgs, strict=True)]
    speed_objective = parts[0] if len(parts) == 1 else SummedObjective(parts)
    rng = np.random.default_rng(cfg.run.seed)
    t0 = time.perf_counter()
    with Progress(
        TextColumn("[bold]tune-pid"),
        BarColumn(),
        TextColumn("gen {task.completed}/{task.total}"),
        TextColumn("best {task.fields[best]:.5g}"),
        TimeRemainingColumn(),
        transient=True,
        disable=not progress,
    ) as bar:
        task = bar.add_task("pso", total=settings.pso.generations, best=float("nan"))
        result = tune_pid(
            speed_objective, settings, rng, callback=lambda g, r: bar.update(task, completed=g, best=r.best_cost)
        )
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    label = " ".join(sc.name for sc in scenarios)
    (out / "gains.toml").write_text(
        gains_toml(result.best_x, label, optimizer, cfg.run.seed, result.best_cost, cfg.pid.mode, objective)
    )
    pd.DataFrame(
        {
            "generation": np.arange(len(result.best_history)),
            "best_cost": result.best_history,
            "mean_cost": result.mean_history,
        }
    ).to_parquet(out / "history.parquet", index=False)
    ylabel = "speed MSE [(m/s)^2]" if objective == "mse" else "comfort objective [-]"
    convergence_figure(result, out / "convergence.png", f"{label}: {optimizer} convergence", ylabel)
    summary: dict[str, Any] = {
        "scenario": label,
        "optimizer": optimizer,
        "objective": objective,
        "pid_mode": cfg.pid.mode,
        "seed": cfg.run.seed,
        "kp": float(result.best_x[0]),
        "ki": float(result.best_x[1]),
        "kd": float(result.best_x[2]),
        "tuning_model_cost": result.best_cost,
        "evaluations": result.evaluations,
        "tuning_wall_s": wall,
    }
    for sc, c, part in zip(scenarios, cfgs, parts, strict=True):
        figure = out / ("speed.png" if len(names) == 1 else f"speed-{sc.name}.png")
        figures = _outcomes(sc, c, part, result.best_x, figure)
        if len(names) == 1:
            summary.update(figures)
        else:
            summary[sc.name] = figures
    if pareto:
        summary["pareto_points"] = write_pareto(scenarios[0], cfg, parts[0], result.best_x, out)
    return summary


def _outcomes(
    scenario: Scenario, cfg: RunConfig, objective: SpeedObjective, gains: np.ndarray, figure: Path
) -> dict[str, Any]:
    """The tuned gains' figures on the tuning model and on the full plant (closed loop with the
    lateral E-MPC, whose speed trace goes to ``figure``)."""
    outcome = objective.outcomes(gains)[0]
    figures: dict[str, Any] = {
        "tuning_model_speed_mse": float(outcome[SPEED_MSE]),
        "tuning_model_jerk_rms": float(outcome[JERK_RMS]),
        "tuning_model_reversals": int(outcome[REVERSALS]),
        "tuning_model_energy_wh": float(outcome[ENERGY_WH]),
    }
    kp, ki, kd = (float(g) for g in gains)
    run = simulate(scenario, dataclasses.replace(cfg, pid=dataclasses.replace(cfg.pid, kp=kp, ki=ki, kd=kd)))
    from avctl.report.figures import fig_speed

    fig_speed([run]).savefig(figure, dpi=110)
    for key in ("speed_mse_mps2", "longitudinal_jerk_rms_mps3", "pedal_reversals", "energy_wh", "energy_wh_per_km"):
        figures[f"full_plant_{key}"] = run.metrics[key]
    figures["full_plant_status"] = run.status
    return figures


def check_pareto_available() -> None:
    """A clear error before the swarm runs when pymoo (the ``tuning`` extra) is missing."""
    try:
        import pymoo  # noqa: F401
    except ImportError:
        raise ConfigError("--pareto needs pymoo: pip install 'avctl[tuning]'") from None


def pareto_front(
    objective: SpeedObjective, bounds: np.ndarray, seed: int, population: int = 40, generations: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """NSGA-II (pymoo) on (speed MSE, comfort, energy per km); returns the non-dominated gains and
    their three objectives. Comfort is the objective's jerk and reversal terms
    (:class:`~avctl.tuning.pid_tuning.ObjectiveWeights`)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize as moo_minimize

    class Front(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=3, n_obj=3, xl=bounds[:, 0], xu=bounds[:, 1])

        def _evaluate(self, x, out, *args, **kwargs):  # type: ignore[no-untyped-def]
            out["F"] = trade_offs(objective, objective.outcomes(x))

    res = moo_minimize(Front(), NSGA2(pop_size=population), ("n_gen", generations), seed=seed, verbose=False)
    return np.atleast_2d(res.X), np.atleast_2d(res.F)


def trade_offs(objective: SpeedObjective, outcomes: np.ndarray) -> np.ndarray:
    """(speed MSE, comfort, energy Wh/km) of each row of outcomes."""
    w = objective.weights
    minutes = objective.duration_s / 60.0
    comfort = (outcomes[:, JERK_RMS] / w.jerk_scale_mps3) ** 2 + w.reversal_weight_per_min * outcomes[
        :, REVERSALS
    ] / minutes
    km = np.maximum(outcomes[:, DISTANCE_M], 1.0) / 1000.0
    return np.column_stack([outcomes[:, SPEED_MSE], comfort, outcomes[:, ENERGY_WH] / km])


def _shipped_trade_offs(scenario: Scenario, mode: str, kind: str) -> np.ndarray:
    """(speed MSE, comfort, energy) of the PID mode's shipped gains on the scenario."""
    shipped = load_run_config(None, [f"pid.mode={mode}"], scenario.name)
    objective = _objective(scenario, shipped, kind)
    return trade_offs(objective, objective.outcomes(np.array([shipped.pid.kp, shipped.pid.ki, shipped.pid.kd])))[0]


def write_pareto(scenario: Scenario, cfg: RunConfig, objective: SpeedObjective, tuned: np.ndarray, out: Path) -> int:
    """pareto.csv and pareto.png: the front, with the just-tuned gains and the shipped gains of
    both PID modes marked; returns the front's size."""
    bounds = TuningSettings.for_mode(cfg.pid.mode).bounds
    x, f = pareto_front(objective, bounds, cfg.run.seed)
    pd.DataFrame(
        np.column_stack([x, f]), columns=["kp", "ki", "kd", "speed_mse_mps2", "comfort", "energy_wh_per_km"]
    ).to_csv(out / "pareto.csv", index=False)
    marks = {"tuned now": trade_offs(objective, objective.outcomes(tuned))[0]}
    for mode in ("production", "paper"):
        marks[f"shipped, {mode} mode"] = _shipped_trade_offs(scenario, mode, objective.kind)
    from avctl.report.canvas import subplots

    fig, ax = subplots(figsize=(7, 5))
    sc = ax.scatter(f[:, 0], f[:, 1], c=f[:, 2], cmap="viridis", s=22, label="NSGA-II front")
    fig.colorbar(sc, ax=ax, label="energy [Wh/km]")
    for (name, point), marker in zip(marks.items(), ("*", "D", "X"), strict=True):
        ax.scatter(
            point[0],
            point[1],
            marker=marker,
            s=140,
            edgecolor="k",
            facecolor="w",
            label=f"{name} ({point[2]:.0f} Wh/km)",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("speed MSE [(m/s)^2]")
    w = objective.weights
    ax.set_ylabel(f"comfort: (jerk RMS / {w.jerk_scale_mps3:g} m/s^3)^2 + {w.reversal_weight_per_min:g} reversals/min")
    ax.set_title(f"{scenario.name}: speed error, comfort and energy of the PID gains")
    ax.legend(fontsize=8)
    fig.savefig(out / "pareto.png", dpi=110)
    return int(len(x))
