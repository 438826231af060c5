"""One scenario run into a directory with all its outputs (``avctl run``, and each file of a batch).

Each run's data (metrics, trace, configuration) is written first; then the optional outputs (the
solution and CommonRoad's verdict on it, the figures, the animation), each on its own: one that
fails is a warning, recorded in ``outputs_failed``, never the run's end.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from avctl import strict_json

if TYPE_CHECKING:
    from avctl.settings.run import RunConfig
    from avctl.sim.result import RunResult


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


def run_into(
    cfg: RunConfig, scenario: str, out: Path, figures: bool, animate: bool = False,
    verdict_processes: int | None = None, time_limit_s: float | None = None,
) -> list[RunResult]:  # fmt: skip
    """Run a scenario, every planning problem of a CommonRoad file in turn (``problem-ID/`` each
    when it has several), into ``out``. Each run's data (metrics, trace, configuration) is written
    first; then the optional outputs (the solution and CommonRoad's verdict on it, the figures,
    the animation), each on its own: one that fails is a warning, recorded in ``outputs_failed``.
    ``time_limit_s``: the wall time the runs and the verdict have together; a run still going then
    ends with status ``timeout`` (its trace kept), a verdict is stopped and ``unjudgeable``."""
    from avctl.report.commonroad_output import write_traffic
    from avctl.sim.commonroad_file import solve_file
    from avctl.sim.loop import scenario_for, simulate
    from avctl.sim.warmup import compile_first_run

    compile_first_run(scenario, cfg)  # a first run's kernels, on two cores (not in the run's log)
    deadline = None if time_limit_s is None else time.monotonic() + time_limit_s
    with run_log(out):
        if is_commonroad(scenario):
            results = solve_file(scenario, cfg, deadline=deadline)
        else:
            results = [simulate(scenario_for(scenario, cfg), cfg, deadline=deadline)]
        dirs = [out] if len(results) == 1 else [out / f"problem-{r.metrics['planning_problem_id']}" for r in results]
        for result, d in zip(results, dirs, strict=True):
            result.save(d)  # the data first: a failed figure must not lose it
        if is_commonroad(scenario):
            for result, d in zip(results, dirs, strict=True):
                if cfg.traffic.mode == "sumo":  # as simulated, or as recorded where SUMO fell back
                    simulated = result.metrics.get("traffic") == "sumo"
                    result.metrics["traffic_xml"] = "simulated" if simulated else "recorded"
                    _optional(result, d, "traffic.xml", partial(write_traffic, result, d / "traffic.xml"))
            _solution_and_verdict(results, dirs, out, verdict_processes, deadline)
        for result, d in zip(results, dirs, strict=True):
            _optional_outputs(result, d, figures, animate)
        if len(results) > 1:
            _write_summary(results, dirs, out)
    return results


def is_commonroad(scenario: str) -> bool:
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
    warn(result, f"{output} {what} {why}" if what == "drawn without" else f"{output} {what} ({why})")
    result.metrics.setdefault("outputs_failed", {})[output] = f"{what} {why}" if what == "drawn without" else why
    result.write_metrics(directory)


def warn(result: RunResult, text: str) -> None:
    """A warning on stderr that names the run's scenario (in a batch, one of many files)."""
    print(f"avctl: warning: {result.scenario}: {text}", file=sys.stderr)


def _solution_and_verdict(results: list[RunResult], dirs: list[Path], out: Path, processes: int | None,
                          deadline: float | None = None) -> None:  # fmt: skip
    """``solution.xml`` (every planning problem) and CommonRoad's verdict on it in each run's metrics
    (its feasibility test on ``processes`` cores; default all; stopped at ``deadline``)."""
    from avctl.report.commonroad_output import declared, write_solution
    from avctl.report.commonroad_verdict import judge_solution

    def verdict() -> None:
        judged = judge_solution(results[0], out / "solution.xml", processes, deadline)
        if judged.unjudgeable:
            logging.getLogger("avctl").warning("solution not judged: %s", judged.unjudgeable)
            warn(results[0], f"solution not judged ({judged.unjudgeable})")
        for result, d in zip(results, dirs, strict=True):
            result.metrics.update(judged.metrics(declared(result)[2]))
            if judged.timed_out:
                result.metrics["verdict_timed_out"] = True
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
    (out / "metrics.json").write_text(strict_json.dumps(summary, indent=2) + "\n")


SOLUTION_KEYS = ("solution_valid", "solution_invalid_reason", "solution_impossible", "solution_unjudgeable",
                 "verdict_timed_out", "solution_feasible",
                 "solution_cost", "cost_tr1", "verdict_s", "solution_vehicle", "solution_vehicle_model",
                 "solution_cost_function")  # fmt: skip
"""What a file's summary (several planning problems) holds of its one solution."""


def _finite_or_none(v: object) -> object:
    return v if not isinstance(v, float) or math.isfinite(v) else None
