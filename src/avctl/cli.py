"""The ``avctl`` command line.

User errors (bad files, keys, values, scenarios) print one line on stderr and exit with code 2;
an unexpected exception is a bug: it says so, where to report it, and exits with code 1
(``AVCTL_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import argparse
import atexit
import gc
import os
import sys
import threading
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

from avctl import strict_json
from avctl.errors import AvctlError, ConfigError, ScenarioError

if TYPE_CHECKING:
    from avctl.settings.run import RunConfig
    from avctl.sim.result import RunResult

BUG_REPORT = "this is a bug in avctl; please report it with the command line on the project's issue tracker"


DEFAULT_FILE_TIMEOUT_S = 600.0
"""``--file-timeout``'s default [s]: ten minutes, far beyond any file's run and verdict (about 1 s
on the corpus of 101), short of letting one map stop a batch."""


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

    run = sub.add_parser("run", help="run a scenario with one controller, or many files at once")
    run.add_argument(
        "scenario",
        nargs="+",
        help="a built-in name (see `avctl scenarios`), a scenario .toml file or a CommonRoad file; several "
        "files or a folder run as a batch (a process pool, summary.json)",
    )
    run.add_argument(
        "--controller",
        default=None,
        help="e-mpc (default), mpc, joint-mpc, pure-pursuit, stanley, lqr, or your own: FILE.py:CLASS, "
        "MODULE:CLASS or an avctl.controllers entry point",
    )
    _plant_option(run)
    _planner_option(run)
    run.add_argument("--out", help="output directory (default runs/SCENARIO-CONTROLLER[-PLANT])")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--animate", action="store_true", help="also write run.gif, an animated top view")
    batch = run.add_mutually_exclusive_group()
    batch.add_argument("--workers", type=int, help="a batch's local worker processes (default: all cores)")
    batch.add_argument("--scheduler", help="run a batch on a Dask cluster, e.g. tcp://host:8786")
    run.add_argument(
        "--force", action="store_true", help="run a batch's files again even where their outputs are complete"
    )
    run.add_argument(
        "--file-timeout",
        type=float,
        default=DEFAULT_FILE_TIMEOUT_S,
        metavar="SECONDS",
        help="a file's wall-clock limit, its run and its verdict together (default %(default)g s): past it, "
        "status timeout, and a batch goes on",
    )
    _common(run)

    cmp_ = sub.add_parser("compare", help="run several controllers on one scenario, side by side")
    cmp_.add_argument("scenario")
    cmp_.add_argument("--controllers", default="e-mpc,mpc", help="comma-separated, e.g. e-mpc,mpc,lqr,my_law.py:MyLaw")
    _plant_option(cmp_)
    _planner_option(cmp_)
    cmp_.add_argument("--out", help="output directory (default runs/SCENARIO-compare[-PLANT])")
    _common(cmp_)

    tune = sub.add_parser(
        "tune",
        aliases=["tune-pid"],
        help="tune a controller's settings on a set of cases, judged on held-out ones (the PID's gains "
        "when no --param is given)",
    )
    tune.add_argument("scenario", nargs="*", help="the PID's gains (no --param): the scenarios to tune them on")
    tune.add_argument("--train", help="the training set: a campaign spec (.toml) or CommonRoad files (a folder)")
    tune.add_argument("--test", action="append", default=[], help="a held-out test set (repeatable); without "
                      "one, the training set is split by location")  # fmt: skip
    tune.add_argument("--test-share", type=float, default=0.5, help="the share held out by the split (0.5)")
    tune.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=LOW:HIGH[:lin|log|int]",
                      help="a setting to tune, its range and scale (repeatable)")  # fmt: skip
    tune.add_argument("--controller", help="the controller every case runs (default: the set's own, or e-mpc)")
    tune.add_argument("--optimizer", choices=("improved-pso", "pso", "cma", "nsga2"), default="improved-pso")
    tune.add_argument(
        "--objective",
        action="append",
        default=[],
        help="with --param: '[W*]METRIC[@mean|worst|median|gmean|qNN|ratio] + ...' (repeat for a Pareto front, nsga2); "
        "the PID's gains: comfort (speed error, jerk, reversals, energy; default) or mse (the paper's)",
    )
    tune.add_argument("--budget", type=int, default=40, help="candidates to evaluate (the defaults not counted)")
    tune.add_argument("--population", type=int, default=8, help="candidates a generation")
    tune.add_argument("--min-damping", type=float, help="the least closed-loop damping of an MPC's candidate "
                      "(default 0.5 when mpc.* is tuned; 0: no constraint)")  # fmt: skip
    tune.add_argument("--workers", type=int, help="local worker processes (default: one a core)")
    tune.add_argument("--scheduler", help="a Dask scheduler address (tcp://host:8786) instead of the local pool")
    tune.add_argument("--pareto", action="store_true", help="the PID's gains: also the NSGA-II front (pymoo)")
    tune.add_argument("--out", help="output directory (default runs/NAME-tune)")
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


def _config(args: argparse.Namespace, controller: str | None) -> RunConfig:
    """The run's resolved configuration: the file, the overrides, the controller and the seed."""
    from avctl.settings.run import load_run_config

    return load_run_config(args.config, _overrides(args), args.scenario, controller, args.seed)


def cmd_run(args: argparse.Namespace) -> int:
    from avctl.report.tables import print_table
    from avctl.road.commonroad.interactive import interactive_overrides, is_interactive, scenario_in
    from avctl.runs import is_commonroad, run_into

    if len(args.scenario) > 1 or (Path(args.scenario[0]).is_dir() and not is_interactive(args.scenario[0])):
        return cmd_batch(args)
    args.scenario = args.scenario[0]
    if is_interactive(args.scenario):  # a competition folder: its .cr.xml, with SUMO's traffic of the folder
        args.overrides = interactive_overrides(args.scenario, args.overrides)
        args.scenario = str(scenario_in(args.scenario))
    if is_commonroad(args.scenario) and not Path(args.scenario).is_file():
        raise ScenarioError(f"{args.scenario}: no such file")  # before its output directory is made

    # Named after what runs: the resolved configuration's controller and plant, however set.
    cfg = _config(args, args.controller)
    out = _out_dir(args, _label(cfg.run.controller), cfg.run.plant)
    results = run_into(cfg, args.scenario, out, not args.no_figures, args.animate, time_limit_s=_file_timeout(args))
    print_table(results, labels=[_problem_label(r) for r in results] if len(results) > 1 else None)
    for r in results:
        who = f"{_problem_label(r)}: " if len(results) > 1 else ""
        print(f"{who}status: {r.status}{' (' + r.message + ')' if r.message else ''}")
    verdict = results[0].metrics.get("solution_valid")
    if results[0].metrics.get("solution_unjudgeable"):
        print(f"solution: not judged ({results[0].metrics['solution_unjudgeable']})")
    if verdict is not None:
        why = results[0].metrics.get("solution_invalid_reason", "")
        print("solution: valid (CommonRoad's solution checker accepts it)" if verdict else f"solution: invalid ({why})")
        if results[0].metrics.get("solution_impossible"):
            print(f"no solution of this file can be valid: {results[0].metrics['solution_impossible']}")
    what = "metrics.json, trace.parquet, config.toml" + (", figures" if not args.no_figures else "")
    if len(results) > 1:
        what = f"problem-ID/ for each of {len(results)} planning problems ({what}), solution.xml, metrics.json"
    elif is_commonroad(args.scenario):
        what += ", solution.xml" + (", traffic.xml" if cfg.traffic.mode == "sumo" else "")
    print(f"wrote {out}/ ({what})")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    """``avctl run`` of several files or a folder (:mod:`avctl.campaign.batch`)."""
    from rich.console import Console

    from avctl.campaign.batch import plan_batch, run_batch, scenario_files, settings_of, table_rows
    from avctl.forking import cores
    from avctl.report.tables import print_rows
    from avctl.road.commonroad.interactive import folder_of
    from avctl.settings.run import load_run_config

    files = scenario_files(args.scenario)
    if args.workers is not None and args.workers < 1:
        raise AvctlError(f"--workers must be >= 1, got {args.workers}")
    # The settings, resolved for the first file: a bad --set or config fails here, before any worker.
    cfg = load_run_config(args.config, _overrides(args), str(files[0]), args.controller, args.seed)
    plant = cfg.run.plant if cfg.run.plant != "avctl" else ""
    out = Path(args.out or f"runs/batch-{_label(cfg.run.controller)}" + (f"-{plant}" if plant else ""))
    workers = args.workers or cores()
    settings = settings_of(args.config, _overrides(args), args.controller, args.seed, not args.no_figures, args.animate)
    # The feasibility test of each file's verdict runs on the cores its worker leaves.
    jobs = plan_batch(args.scenario, out, settings, 1 if args.scheduler else max(1, cores() // workers),
                      _file_timeout(args))  # fmt: skip
    sumo = cfg.traffic.mode == "sumo" or any(folder_of(j.scenario) is not None for j in jobs)
    summary = run_batch(jobs, out, workers, args.scheduler, args.force, sumo=sumo)
    title = f"{len(jobs)} files, {summary['total']['workers']} workers"
    print_rows(*table_rows(summary), title, Console(width=None if sys.stdout.isatty() else 150))
    failed = [r for r in summary["files"] if r["status"] in ("invalid", "error", "worker-died")]
    for r in failed:
        said = r["error"] if r["error"].startswith(r["file"]) else f"{r['file']}: {r['error']}"  # named once
        print(f"avctl: {'error' if r['status'] == 'invalid' else r['status']}: {said}", file=sys.stderr)
    print(f"wrote {out}/ (NAME/ for each of {len(jobs)} files, as `avctl run FILE` writes them; summary.json)")
    if any(r["status"] != "invalid" for r in failed):
        return 1
    return 2 if failed else 0


def _file_timeout(args: argparse.Namespace) -> float:
    if not args.file_timeout > 0:
        raise AvctlError(f"--file-timeout must be > 0 seconds, got {args.file_timeout}")
    return float(args.file_timeout)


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
    from avctl.runs import run_into

    out = _out_dir(args, "compare")
    results = [r for c in controllers for r in run_into(_config(args, c), args.scenario, out / _label(c), False)]
    save_figures(results, out)
    (out / "compare.md").write_text(markdown_table(results) + "\n")
    print_table(results)
    print(f"wrote {out}/ (one directory a controller, overlaid figures, compare.md)")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    if not args.param:
        return _tune_pid(args)
    from avctl.report.tables import print_rows
    from avctl.tuning.tune_command import TuneRequest, run_tuning, table_rows

    if not args.train or args.scenario:
        raise ConfigError("avctl tune --param ...: give the training set as --train SPEC.toml|FOLDER, not a scenario")
    out = Path(args.out or f"runs/{Path(args.train).stem}-tune")
    request = TuneRequest(
        args.train, args.param, args.objective, args.test, args.controller, args.config, args.overrides,
        args.optimizer, args.budget, args.population, args.seed if args.seed is not None else 0, args.test_share,
        args.min_damping, args.workers, args.scheduler,
    )  # fmt: skip
    summary = run_tuning(request, out)
    from rich.console import Console

    title = f"avctl tune: {summary['candidates']} candidates, {summary['optimizer']}"
    print_rows(*table_rows(summary), title, Console(width=None if sys.stdout.isatty() else 150))
    print(
        f"wrote {out}/ (best.toml, history.parquet, report.md, summary.json, convergence.png, worst_test.png"
        + (", pareto.png" if summary["front"] else "")
        + f"); use: avctl run SCENARIO --config {out}/best.toml"
    )
    return 0


def _tune_pid(args: argparse.Namespace) -> int:
    """The speed PID's gains on the fast longitudinal model (``avctl tune-pid``)."""
    from avctl.tuning.command import tune_and_write

    if not args.scenario:
        raise ConfigError("avctl tune: give scenarios to tune the PID's gains on, or --param and --train")
    if args.optimizer not in ("improved-pso", "pso"):
        raise ConfigError(f"--optimizer {args.optimizer}: the PID's gains take improved-pso or pso")
    objective = args.objective[-1] if args.objective else "comfort"
    if objective not in ("comfort", "mse") or len(args.objective) > 1:
        raise ConfigError(f"--objective {objective!r}: the PID's gains take comfort or mse (once)")
    out = _out_dir(args, "tune-pid")
    summary = tune_and_write(
        args.scenario, args.optimizer, args.config, args.overrides, args.seed, out, objective, args.pareto
    )
    print(strict_json.dumps(summary, indent=2))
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
    "tune": cmd_tune,
    "tune-pid": cmd_tune,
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
