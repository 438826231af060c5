"""avctl's public Python API: the functions behind the command line, and the protocols your own
controller implements. Everything here is importable from ``avctl`` itself.

Examples
--------
>>> import avctl
>>> result = avctl.simulate("paper-lane-change")
>>> result.status
'ok'
>>> bool(result.metrics["lateral_max_abs_m"] < 0.05)
True
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from avctl.control.factory import ControllerSetup
from avctl.control.interfaces import (
    Command,
    Controller,
    LateralContext,
    LateralLaw,
    LongitudinalContext,
    LongitudinalLaw,
    Measurement,
    StepInfo,
)
from avctl.road.scenario import Scenario
from avctl.settings.run import CONTROLLERS, RunConfig
from avctl.sim.result import RunResult

__all__ = [
    "CONTROLLERS",
    "Command",
    "Controller",
    "ControllerSetup",
    "LateralContext",
    "LateralLaw",
    "LongitudinalContext",
    "LongitudinalLaw",
    "Measurement",
    "RunConfig",
    "RunResult",
    "Scenario",
    "StepInfo",
    "compare",
    "load_config",
    "load_scenario",
    "run_campaign",
    "scenarios",
    "simulate",
    "solve",
    "tune",
    "tune_pid",
]


def scenarios() -> dict[str, str]:
    """The built-in scenarios, by name, with a line on each.

    Examples
    --------
    >>> import avctl
    >>> "paper-lane-change" in avctl.scenarios()
    True
    """
    from avctl.road.library import DESCRIPTIONS

    return dict(DESCRIPTIONS)


def load_config(
    file: str | Path | None = None,
    overrides: Iterable[str] = (),
    *,
    scenario: str | None = None,
    controller: str | None = None,
    seed: int | None = None,
) -> RunConfig:
    """The configuration of a run: defaults, then ``file`` (TOML), then ``overrides``.

    Parameters
    ----------
    file
        A run configuration TOML file, as a run's ``config.toml``.
    overrides
        ``"section.key=value"`` strings, as ``--set`` takes them.
    scenario
        The scenario's name or file: in the PID's paper mode, its PSO-tuned gains apply.
    controller
        ``run.controller``: a built-in name (`CONTROLLERS`) or a plugin spec.
    seed
        ``run.seed``, the seed every random draw of the run derives from.

    Returns
    -------
    RunConfig
        Frozen dataclasses, one per section; ``dataclasses.replace`` makes variants.

    Raises
    ------
    avctl.errors.ConfigError
        A malformed file, an unknown section or key, an out-of-range value.

    Examples
    --------
    >>> import avctl
    >>> cfg = avctl.load_config(overrides=["vehicle.mass_kg=1700"])
    >>> cfg.vehicle.mass_kg, cfg.nominal.vehicle.mass_kg  # the plant's car, the controller's
    (1700.0, 1575.0)
    """
    from avctl.settings.run import load_run_config

    return load_run_config(file, list(overrides), scenario, controller, seed)


def load_scenario(source: str | Path, config: RunConfig | None = None) -> Scenario:
    """A scenario: a built-in name, a scenario TOML file or a CommonRoad XML file.

    ``config``'s ``[scenario]`` options (speed, friction, wind, duration) apply; a CommonRoad
    route is smoothed to the turning radius of ``config``'s nominal car.

    Examples
    --------
    >>> import avctl
    >>> sc = avctl.load_scenario("paper-lane-change")
    >>> round(sc.path.length_m), sc.duration_s
    (140, 8.6)
    """
    from avctl.sim.loop import scenario_for

    return scenario_for(str(source), config if config is not None else load_config(scenario=str(source)))


def _config_for(name: str, config: RunConfig | None, overrides: Iterable[str]) -> RunConfig:
    """``config`` (default: `load_config` for the scenario ``name``) with ``overrides`` applied."""
    overrides = list(overrides)
    if config is None:
        return load_config(overrides=overrides, scenario=name)
    if overrides:
        from avctl.config import apply_overrides
        from avctl.settings.run import build_config

        return build_config(apply_overrides(config.to_dict(), overrides), "the configuration + overrides")
    return config


def _scenario_and_config(
    scenario: str | Path | Scenario, config: RunConfig | None, overrides: Iterable[str]
) -> tuple[Scenario, RunConfig]:
    name = scenario.name if isinstance(scenario, Scenario) else str(scenario)
    config = _config_for(name, config, overrides)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(name, config)
    return sc, config


def simulate(
    scenario: str | Path | Scenario,
    config: RunConfig | None = None,
    *,
    controller: Any = None,
    overrides: Iterable[str] = (),
) -> RunResult:
    """Run one closed loop: a controller drives the simulated car through the scenario.

    Parameters
    ----------
    scenario
        A `Scenario`, or a built-in name or file (see `load_scenario`).
    config
        The run's configuration (default: `load_config` for this scenario).
    controller
        What steers (default ``config.run.controller``): a built-in name, a plugin spec
        (``"file.py:Class"``, ``"module:Class"``, an entry point), or your own class or object
        implementing `LateralLaw`, `LongitudinalLaw` or `Controller`.
    overrides
        ``"section.key=value"`` strings applied over ``config``.

    Returns
    -------
    RunResult
        ``.status`` (``"ok"`` or how the run ended), ``.metrics``, ``.trace`` (a pandas DataFrame,
        one row a controller step), ``.plot()`` and ``.save(directory)``.

    Examples
    --------
    >>> import avctl
    >>> r = avctl.simulate("paper-lane-change", controller="mpc", overrides=["scenario.mu=0.8"])
    >>> r.controller, r.status, len(r.trace) > 80
    ('mpc', 'ok', True)
    """
    from avctl.sim.loop import simulate as run_loop

    sc, cfg = _scenario_and_config(scenario, config, overrides)
    return run_loop(sc, cfg, controller)


def solve(
    file: str | Path,
    config: RunConfig | None = None,
    *,
    controller: Any = None,
    overrides: Iterable[str] = (),
) -> list[RunResult]:
    """Drive every planning problem of a CommonRoad file, one run each, in the order of their ids
    (``scenario.planning_problem`` picks one): the cars of the runs before are road users of the
    runs after (recorded: they do not give way), so that the egos do not collide with each other.
    `write_solution` writes them as one solution file, `judge_solution` judges it as CommonRoad's
    benchmark does.

    Examples
    --------
    >>> import avctl, pathlib
    >>> here = pathlib.Path(avctl.__file__).resolve().parents[3]
    >>> xml = here.parent / "shared/data/commonroad/DEU_Moabit-4_1_T-1.xml"
    >>> results = avctl.solve(xml) if xml.exists() else []
    >>> [(r.status, r.metrics["goal_reached"]) for r in results][:1] in ([], [("ok", True)])
    True
    """
    from avctl.sim.commonroad_file import solve_file

    return solve_file(str(file), _config_for(str(file), config, overrides), controller)


def compare(
    scenario: str | Path | Scenario,
    controllers: Sequence[Any] = ("e-mpc", "mpc"),
    config: RunConfig | None = None,
    *,
    overrides: Iterable[str] = (),
) -> list[RunResult]:
    """Run several controllers on one scenario, on the same plant and seed.

    Examples
    --------
    >>> import avctl
    >>> results = avctl.compare("paper-lane-change", ["e-mpc", "lqr"])
    >>> [r.controller for r in results]
    ['e-mpc', 'lqr']
    """
    sc, cfg = _scenario_and_config(scenario, config, overrides)
    return [simulate(sc, cfg, controller=c) for c in controllers]


def tune_pid(
    scenario: str | Path,
    out: str | Path,
    *,
    optimizer: str = "improved-pso",
    objective: str = "comfort",
    pareto: bool = False,
    config_file: str | Path | None = None,
    overrides: Iterable[str] = (),
    seed: int | None = None,
) -> dict[str, Any]:
    """Tune the speed PID's gains offline on the nominal car's longitudinal model (``tune-pid``).

    Writes ``gains.toml`` (load it with ``config_file=``), ``history.parquet`` and figures into
    ``out``; returns the summary: the gains, the objective's terms on the tuning model, and the
    same figures from a closed-loop run on the full plant (``full_plant_*``).

    Examples
    --------
    >>> import tempfile, avctl
    >>> out = tempfile.mkdtemp()
    >>> s = avctl.tune_pid("paper-lane-change", out, seed=1)
    >>> s["full_plant_status"], 0 < s["kp"] <= 5
    ('ok', True)
    >>> cfg = avctl.load_config(f"{out}/gains.toml")
    >>> abs(cfg.pid.kp - s["kp"]) < 1e-6  # gains.toml keeps 6 decimals
    True
    """
    from avctl.tuning.command import tune_and_write

    return tune_and_write(
        str(scenario),
        optimizer,
        None if config_file is None else str(config_file),
        list(overrides),
        seed,
        Path(out),
        objective,
        pareto,
        progress=False,
    )


def tune(
    train: str | Path,
    params: Iterable[str],
    out: str | Path,
    *,
    objectives: Iterable[str] = ("lateral_max_abs_m@worst",),
    tests: Iterable[str | Path] = (),
    controller: str | None = None,
    optimizer: str = "improved-pso",
    budget: int = 40,
    population: int = 8,
    seed: int = 0,
    min_damping: float | None = None,
    config_file: str | Path | None = None,
    overrides: Iterable[str] = (),
    workers: int | None = None,
    scheduler: Any = None,
) -> dict[str, Any]:
    """Tune any settings of a controller on a training set, judged on held-out ones (``avctl tune``).

    ``train``: a campaign spec or CommonRoad files (a folder). ``params``:
    ``"section.key=LOW:HIGH[:lin|log|int]"``. ``objectives``: ``"[W*]METRIC[@mean|worst|median|qNN]
    + ..."`` (several make a Pareto front: ``optimizer="nsga2"``). ``tests``: held-out sets (none:
    ``train`` split by location). Writes ``best.toml``, ``history.parquet``, ``report.md``,
    ``summary.json`` and figures into ``out`` and returns the summary; run again into the same
    ``out``, it resumes from its cache.

    Examples
    --------
    >>> import pathlib, tempfile, avctl
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "wet.toml").write_text('''
    ... [campaign]
    ... name = "wet"
    ... scenario = "falcone-dlc"
    ... samples = 2
    ... [base]
    ... "scenario.duration_s" = 3.0
    ... [random]
    ... "scenario.mu" = { uniform = [0.5, 0.8] }
    ... ''')
    >>> s = avctl.tune(d / "wet.toml", ["mpc.q_lateral=5:80:log"], d / "out", budget=4, population=2, workers=1)
    >>> sorted(s["sets"]), s["candidates"], s["best_damping"] >= 0.5
    (['test: held out', 'train'], 4, True)
    """
    from avctl.tuning.tune_command import TuneRequest, run_tuning

    request = TuneRequest(
        str(train), list(params), list(objectives), [str(t) for t in tests], controller,
        None if config_file is None else str(config_file), list(overrides), optimizer, budget, population, seed,
        min_damping=min_damping, workers=workers, scheduler=scheduler,
    )  # fmt: skip
    return run_tuning(request, Path(out), progress=False)


def run_campaign(
    spec: str | Path, out: str | Path, *, workers: int | None = None, scheduler: Any = None, progress: bool = False
) -> pd.DataFrame:
    """Run (or resume) a Monte Carlo or sweep campaign from a spec file (``avctl campaign``).

    ``workers`` local processes, or a Dask ``scheduler`` (an address or a ``distributed.Client``).
    Returns one row a run: its parameters, status, metrics and the command that replays it alone
    (also in ``out/campaign.parquet``). Run again into the same ``out``, it resumes.

    Examples
    --------
    >>> import pathlib, tempfile, avctl
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "spec.toml").write_text('''
    ... [campaign]
    ... name = "demo"
    ... scenario = "paper-lane-change"
    ... samples = 2
    ... [random]
    ... "scenario.mu" = { uniform = [0.7, 1.0] }
    ... ''')
    >>> rows = avctl.run_campaign(d / "spec.toml", d / "out", workers=1)
    >>> list(rows.status), bool(rows["param.scenario.mu"].between(0.7, 1.0).all())
    (['ok', 'ok'], True)
    """
    from avctl.campaign.runner import run_campaign as run
    from avctl.campaign.spec import load_campaign

    return run(load_campaign(spec), out, workers, scheduler, progress)
