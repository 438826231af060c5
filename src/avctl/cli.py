"""The ``avctl`` command line.

User errors (bad files, keys, values, scenarios) print one line on stderr and exit with code 2;
an unexpected exception is a bug: it says so, where to report it, and exits with code 1
(``AVCTL_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import gc
import json
import logging
import math
import os
import sys
import threading
import traceback
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from avctl.errors import AvctlError

if TYPE_CHECKING:
    from avctl.settings.run import RunConfig
    from avctl.sim.result import RunResult

BUG_REPORT = "this is a bug in avctl; please report it with the command line on the project's issue tracker"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="a run configuration TOML file (sections as in `config.toml` of a run)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one setting, e.g. vehicle.mass_kg=1700 (repeatable)",
    )
    p.add_argument("--seed", type=int, help="the seed all randomness derives from")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avctl",
        description="Coordinated PSO-PID / LPV-MPC control of an "
        "automated car, on a nonlinear two-track vehicle simulator.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the built-in scenarios")

    run = sub.add_parser("run", help="run one scenario with one controller")
    run.add_argument("scenario", help="a built-in name (see `avctl scenarios`) or a scenario .toml file")
    run.add_argument(
        "--controller",
        default=None,
        help="e-mpc (default), mpc, pure-pursuit, stanley, lqr, or your own: FILE.py:CLASS, "
        "MODULE:CLASS or an avctl.controllers entry point",
    )
    _plant_option(run)
    _planner_option(run)
    run.add_argument("--out", help="output directory (default runs/SCENARIO-CONTROLLER[-PLANT])")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--animate", action="store_true", help="also write run.gif, an animated top view")
    _common(run)

    cmp_ = sub.add_parser("compare", help="run several controllers on one scenario, side by side")
    cmp_.add_argument("scenario")
    cmp_.add_argument("--controllers", default="e-mpc,mpc", help="comma-separated, e.g. e-mpc,mpc,lqr,my_law.py:MyLaw")
    _plant_option(cmp_)
    _planner_option(cmp_)
    cmp_.add_argument("--out", help="output directory (default runs/SCENARIO-compare[-PLANT])")
    _common(cmp_)

    tune = sub.add_parser("tune-pid", help="tune the speed PID's gains with a particle swarm")
    tune.add_argument("scenario", nargs="+", help="one or more: several are tuned on at once (one set of gains)")
    tune.add_argument("--optimizer", choices=("improved-pso", "pso"), default="improved-pso")
    tune.add_argument(
        "--objective",
        choices=("comfort", "mse"),
        default="comfort",
        help="comfort: speed error, jerk, reversals and energy (default); mse: the paper's speed MSE",
    )
    tune.add_argument("--pareto", action="store_true", help="also compute the NSGA-II trade-off front (pymoo)")
    tune.add_argument("--out", help="output directory (default runs/SCENARIO-tune-pid)")
    _common(tune)

    camp = sub.add_parser("campaign", help="run a Monte Carlo / sweep campaign from a spec file")
    camp.add_argument("spec", help="campaign spec TOML")
    group = camp.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    group.add_argument("--scheduler", help="a Dask scheduler address, e.g. tcp://host:8786")
    camp.add_argument("--out", help="output directory (default runs/SPEC-NAME)")

    rep = sub.add_parser("report", help="write a self-contained HTML report for a run, comparison or campaign")
    rep.add_argument("directory")
    return parser


def _planner_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--planner",
        default=None,
        help="lane (the route's lane, the default for built-in scenarios), frenet (sampling in the "
        "route's Frenet frame: lane changes, passing, goal windows; the default for CommonRoad files), "
        "reactive (CommonRoad's reactive planner: pip install 'avctl[reactive]'), or your own: "
        "FILE.py:CLASS, MODULE:CLASS or an avctl.planners entry point",
    )
    p.add_argument(
        "--traffic",
        choices=("recorded", "sumo"),
        default=None,
        help="a scenario file's other road users: recorded (its trajectories, the default) or sumo "
        "(co-simulated in SUMO: they react to the car; pip install 'avctl[sumo]')",
    )


def _plant_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plant",
        default=None,
        help="the simulated car: avctl (ours, the default), commonroad-mb or "
        "commonroad-std (pip install 'avctl[commonroad]')",
    )


def _out_dir(args: argparse.Namespace, what: str, plant: str | None = None) -> Path:
    """``--out``, or runs/NAME-WHAT[-PLANT]: NAME is a scenario file's stem or the built-in's name
    (several scenarios' names joined by ``+``)."""
    if args.out:
        return Path(args.out)
    scenarios = args.scenario if isinstance(args.scenario, list) else [args.scenario]
    name = "+".join(Path(s).stem if Path(s).suffix else s for s in scenarios)
    plant = plant or getattr(args, "plant", None)
    return Path(f"runs/{name}-{what}" + (f"-{plant}" if plant and plant != "avctl" else ""))


def _label(controller: str) -> str:
    """A controller's name as a directory: a plugin ``path/law.py:MyLaw`` is ``MyLaw``."""
    return controller.rpartition(":")[2] or controller


def cmd_scenarios(args: argparse.Namespace) -> int:
    from avctl.road.library import DESCRIPTIONS

    width = max(map(len, DESCRIPTIONS))
    for name, text in DESCRIPTIONS.items():
        print(f"{name:<{width}}  {text}")
    return 0


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = list(args.overrides)
    if getattr(args, "plant", None):
        extra.append(f"run.plant={args.plant}")
    if getattr(args, "planner", None):
        extra.append(f"run.planner={args.planner}")
    if getattr(args, "traffic", None):
        extra.append(f"traffic.mode={args.traffic}")
    return extra


@contextlib.contextmanager
def run_log(out: Path):  # type: ignore[no-untyped-def]
    """Third-party messages (commonroad-io's, Python warnings) of a run go to ``out/run.log``."""
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / "run.log", mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    loggers = [logging.getLogger("avctl"), logging.getLogger("py.warnings")]
    for lg in loggers:
        lg.addHandler(handler)
        lg.setLevel(logging.INFO)
        lg.propagate = False
    logging.captureWarnings(True)
    try:
        yield
    finally:
        logging.captureWarnings(False)
        for lg in loggers:
            lg.removeHandler(handler)
        handler.close()


def _config(args: argparse.Namespace, controller: str | None) -> RunConfig:
    """The run's resolved configuration: the file, the overrides, the controller and the seed."""
    from avctl.settings.run import load_run_config

    return load_run_config(args.config, _overrides(args), args.scenario, controller, args.seed)


def _run_one(cfg: RunConfig, scenario: str, out: Path, figures: bool, animate: bool = False) -> list[RunResult]:
    """Run a scenario, every planning problem of a CommonRoad file in turn (``problem-ID/`` each
    when it has several), into ``out``. Each run's data (metrics, trace, configuration) is written
    first; then the optional outputs (the solution and CommonRoad's verdict on it, the figures,
    the animation), each on its own: one that fails is a warning, recorded in ``outputs_failed``."""
    from avctl.api import solve
    from avctl.report.commonroad_output import write_traffic
    from avctl.sim.loop import scenario_for, simulate
    from avctl.sim.warmup import compile_first_run

    compile_first_run(scenario, cfg)  # a first run's kernels, on two cores (not in the run's log)
    with run_log(out):
        if _is_commonroad(scenario):
            results = solve(scenario, cfg)
        else:
            results = [simulate(scenario_for(scenario, cfg), cfg)]
        dirs = [out] if len(results) == 1 else [out / f"problem-{r.metrics['planning_problem_id']}" for r in results]
        for result, d in zip(results, dirs, strict=True):
            result.save(d)  # the data first: a failed figure must not lose it
        if _is_commonroad(scenario):
            for result, d in zip(results, dirs, strict=True):
                if cfg.traffic.mode == "sumo":  # as simulated, or as recorded where SUMO fell back
                    simulated = result.metrics.get("traffic") == "sumo"
                    result.metrics["traffic_xml"] = "simulated" if simulated else "recorded"
                    _optional(result, d, "traffic.xml", partial(write_traffic, result, d / "traffic.xml"))
            _solution_and_verdict(results, dirs, out)
        for result, d in zip(results, dirs, strict=True):
            _optional_outputs(result, d, figures, animate)
        if len(results) > 1:
            _write_summary(results, dirs, out)
    return results


def _is_commonroad(scenario: str) -> bool:
    return scenario.endswith((".xml", ".pb"))


def _optional(result: RunResult, directory: Path, output: str, make: Callable[[], object]) -> None:
    """Make one optional output; a failure is one warning line (on stderr and in run.log) and an
    ``outputs_failed`` entry in the run's metrics.json, never the run's end. ``make`` may return
    a list of the layers it left out (a figure drawn without one), recorded the same way."""
    try:
        made = make()
    except Exception as exc:  # noqa: BLE001 - an optional output must not fail a run
        why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:300]
        _output_failed(result, directory, output, "not written", why)
        return
    if isinstance(made, list) and made and all(isinstance(x, str) for x in made):
        _output_failed(result, directory, output, "drawn without", "; ".join(made))


def _output_failed(result: RunResult, directory: Path, output: str, what: str, why: str) -> None:
    logging.getLogger("avctl").warning("%s %s: %s", output, what, why)
    print(f"avctl: warning: {output} {what} {why}" if what == "drawn without" else
          f"avctl: warning: {output} {what} ({why})", file=sys.stderr)  # fmt: skip
    result.metrics.setdefault("outputs_failed", {})[output] = f"{what} {why}" if what == "drawn without" else why
    result.write_metrics(directory)


def _solution_and_verdict(results: list[RunResult], dirs: list[Path], out: Path) -> None:
    """``solution.xml`` (every planning problem) and CommonRoad's verdict on it in each run's metrics."""
    from avctl.report.commonroad_output import declared, write_solution
    from avctl.report.commonroad_verdict import judge_solution

    def verdict() -> None:
        judged = judge_solution(results[0], out / "solution.xml")
        for result, d in zip(results, dirs, strict=True):
            result.metrics.update(judged.metrics(declared(result)[2]))
            result.write_metrics(d)

    written: list[object] = []
    path = out / "solution.xml"
    _optional(results[0], dirs[0], "solution.xml", lambda: written.append(write_solution(results, path)))
    if written:
        _optional(results[0], dirs[0], "solution verdict", verdict)


def _optional_outputs(result: RunResult, d: Path, figures: bool, animate: bool) -> None:
    if figures:
        from avctl.report.commonroad_output import scenario_figure
        from avctl.report.figures import save_figures

        _optional(result, d, "figures", lambda: save_figures([result], d))
        _optional(result, d, "scenario.png", lambda: scenario_figure(result, d / "scenario.png"))
    if animate:
        from avctl.report.animation import animate as make_gif

        _optional(result, d, "run.gif", lambda: make_gif(result, d / "run.gif"))


def _write_summary(results: list[RunResult], dirs: list[Path], out: Path) -> None:
    """``out/metrics.json`` of a file with several planning problems: each one's outcome."""
    first = results[0].metrics
    summary: dict[str, object] = {
        "scenario": results[0].scenario.rpartition(" #")[0],
        "controller": results[0].controller,
        "status": next((r.status for r in results if r.status != "ok"), "ok"),
        "planning_problems": [
            {
                "planning_problem_id": r.metrics["planning_problem_id"],
                "directory": d.name,
                "status": r.status,
                "message": r.message,
                "goal_reached": r.metrics.get("goal_reached"),
                "time_to_goal_s": _finite_or_none(r.metrics.get("time_to_goal_s")),
            }
            for r, d in zip(results, dirs, strict=True)
        ],
        "goals_reached": sum(bool(r.metrics.get("goal_reached")) for r in results),
        **{k: first[k] for k in SOLUTION_KEYS if k in first},
    }
    (out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")


SOLUTION_KEYS = ("solution_valid", "solution_invalid_reason", "solution_impossible", "solution_feasible",
                 "solution_cost", "cost_tr1", "verdict_s", "solution_vehicle", "solution_vehicle_model",
                 "solution_cost_function")  # fmt: skip
"""What a file's summary (several planning problems) holds of its one solution."""


def _finite_or_none(v: object) -> object:
    return v if not isinstance(v, float) or math.isfinite(v) else None


def cmd_run(args: argparse.Namespace) -> int:
    from avctl.report.tables import print_table

    # Named after what runs: the resolved configuration's controller and plant, however set.
    cfg = _config(args, args.controller)
    out = _out_dir(args, _label(cfg.run.controller), cfg.run.plant)
    results = _run_one(cfg, args.scenario, out, not args.no_figures, args.animate)
    print_table(results, labels=[_problem_label(r) for r in results] if len(results) > 1 else None)
    for r in results:
        who = f"{_problem_label(r)}: " if len(results) > 1 else ""
        print(f"{who}status: {r.status}{' (' + r.message + ')' if r.message else ''}")
    verdict = results[0].metrics.get("solution_valid")
    if verdict is not None:
        why = results[0].metrics.get("solution_invalid_reason", "")
        print("solution: valid (CommonRoad's solution checker accepts it)" if verdict else f"solution: invalid ({why})")
        if results[0].metrics.get("solution_impossible"):
            print(f"no solution of this file can be valid: {results[0].metrics['solution_impossible']}")
    what = "metrics.json, trace.parquet, config.toml" + (", figures" if not args.no_figures else "")
    if len(results) > 1:
        what = f"problem-ID/ for each of {len(results)} planning problems ({what}), solution.xml, metrics.json"
    elif _is_commonroad(args.scenario):
        what += ", solution.xml" + (", traffic.xml" if cfg.traffic.mode == "sumo" else "")
    print(f"wrote {out}/ ({what})")
    return 0


def _problem_label(result: RunResult) -> str:
    return f"problem {result.metrics.get('planning_problem_id')}"


def cmd_compare(args: argparse.Namespace) -> int:
    from avctl.plugins import is_plugin_spec
    from avctl.report.figures import save_figures
    from avctl.report.tables import markdown_table, print_table
    from avctl.settings.run import CONTROLLERS

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in controllers if c not in CONTROLLERS and not is_plugin_spec(c)]
    if bad or not controllers:
        raise AvctlError(
            f"--controllers: unknown {bad[0]!r} (built-in: {', '.join(CONTROLLERS)}; or FILE.py:CLASS, MODULE:CLASS)"
            if bad
            else "--controllers: give at least one"
        )
    out = _out_dir(args, "compare")
    results = [r for c in controllers for r in _run_one(_config(args, c), args.scenario, out / _label(c), False)]
    save_figures(results, out)
    (out / "compare.md").write_text(markdown_table(results) + "\n")
    print_table(results)
    print(f"wrote {out}/ (one directory a controller, overlaid figures, compare.md)")
    return 0


def cmd_tune_pid(args: argparse.Namespace) -> int:
    from avctl.tuning.command import tune_and_write

    out = _out_dir(args, "tune-pid")
    summary = tune_and_write(
        args.scenario, args.optimizer, args.config, args.overrides, args.seed, out, args.objective, args.pareto
    )
    print(json.dumps(summary, indent=2))
    extra = ", pareto.csv, pareto.png" if args.pareto else ""
    speed = "speed.png" if len(args.scenario) == 1 else "speed-NAME.png a scenario"
    print(f"wrote {out}/ (gains.toml, history.parquet, convergence.png, {speed}{extra})")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from avctl.campaign.runner import run_campaign_command

    return run_campaign_command(args.spec, args.workers, args.scheduler, args.out)


def cmd_report(args: argparse.Namespace) -> int:
    from avctl.report.html import write_report

    sections = []
    if (Path(args.directory) / "campaign.parquet").is_file():
        from avctl.campaign.report import campaign_section

        sections.append(campaign_section(Path(args.directory)))
    print(f"wrote {write_report(args.directory, sections)}")
    return 0


COMMANDS = {
    "scenarios": cmd_scenarios,
    "run": cmd_run,
    "compare": cmd_compare,
    "tune-pid": cmd_tune_pid,
    "campaign": cmd_campaign,
    "report": cmd_report,
}


def main(argv: list[str] | None = None) -> int:
    """Run one command line; returns its exit code."""
    try:
        return _dispatch(argv)
    finally:
        # Free the collision checker's compiled objects before the interpreter's teardown, which
        # otherwise reports each one still alive on stderr (commonroad-drivability-checker).
        gc.collect()


def _dispatch(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except AvctlError as exc:
        print(f"avctl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("avctl: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the last line of defence is the point
        if os.environ.get("AVCTL_DEBUG"):
            traceback.print_exc()
        print(f"avctl: internal error: {type(exc).__name__}: {exc} ({BUG_REPORT})", file=sys.stderr)
        return 1


def entry() -> None:  # pragma: no cover - a process's end; tests/test_cli.py runs it in one
    """The console script: :func:`main`, then out without the interpreter's teardown.

    Freeing numba's, matplotlib's and pandas' objects one by one takes 0.4 s, and collecting them
    first (as :func:`main` does) 0.15 s more: a fifth of a warm ``avctl run``. The OS takes the
    memory back at once. Exit handlers still run and the streams are flushed (every file avctl
    writes is closed by then); with someone else's thread still running, the interpreter ends as
    usual, so that it can wait for it.
    """
    code = _dispatch(None)
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if others:
        gc.collect()  # see main
        sys.exit(code)
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
