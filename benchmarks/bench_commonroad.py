"""Every CommonRoad file in a folder, run as a user runs it: ``avctl run FILE.xml``.

Usage: ``python benchmarks/bench_commonroad.py [FOLDER] [--controller e-mpc] [--workers N]
[--traffic recorded|sumo] [--set KEY=VALUE] [--markdown]`` (default folder
``../shared/data/commonroad/``). Each file runs through the CLI's ``main`` (exit code, run
directory, run.log), in a process pool. ``after_settle`` is the largest |cross-track error| after
the first 3 s, or after the initial offset has halved, whichever is later (runs that ended before
then have none and are left out of its median and p90); the start offset is the distance between
the planning problem's position and the trace's first one; ``solutions_valid`` counts the
solutions CommonRoad's own checker accepts (``valid_solution``, the benchmark's acceptance test,
as ``avctl run`` records it in ``metrics.json``) and ``invalid_reasons`` histograms the checker's
reasons for the others (its exception class, or ``Infeasible`` for a step its vehicle model cannot
drive); ``solutions_infeasible`` lists the files whose solution fails the checker's feasibility
test (run also where another test failed first), ``solution_cost_median`` and ``cost_tr1_median``
are the medians over the valid solutions of their cost (``commonroad_dc.costs``: the solution's own
cost function, and the competition's TR1), ``goal_miss_reasons`` says for each goal missed why
(``goal_miss_reason`` in ``metrics.json``). ``solutions_impossible`` lists the files whose
solutions no car can make valid, and why
(``solution_impossible`` in ``metrics.json``: a road user or the road's edge at the car's initial
state, a goal region off the road); ``solutions_valid_of_possible`` counts against the others. A
file with several planning problems counts once, by its summary.

``--corpus DIR`` runs the folder as one batch, as a user runs it (``avctl run DIR``: a process
pool, a time limit per file, ``summary.json``), and its JSON line measures the corpus: the files
that admit a solution (``solution_impossible`` unset) and how many of those the checker judged
(``admitting_judged``; ``unjudgeable`` counts the verdicts it could not give) and accepts
(``valid``, ``valid_share``); each failure's class (``failures``: ``ours_into_road_user`` (at
fault), ``road_user_from_behind``, ``road_user_from_side``, ``road_boundary``, ``goal_window``
(``goal_windows`` by ``goal_miss_reason``), ``infeasible``, ``other``) with its files
(``failed_files``); the collisions with the car at fault, the TR1 median of the valid solutions,
and the plan median and p99 over every plan of every file (each run's first, which loads the
compiled kernels, left out); ``rows`` (every file a row) and ``timeouts``. A folder of the
CommonRoad competition's interactive folders runs as one too, each folder a file (with
``--traffic sumo``: their own SUMO traffic; ``recorded``, their ``.cr.xml`` alone).

With ``--traffic sumo`` the road users are co-simulated in SUMO and each solution is judged
against the traffic as simulated (``traffic.xml``); the JSON adds ``traffic_step_median_ms`` (the
median over the runs of each run's median co-simulation cost per 0.1 s step: what SUMO adds to the
loop), ``traffic_step_p99_ms`` (the largest of the runs' p99) and ``traffic_fallbacks`` (files run
on recorded traffic, their map not converting). ``plan_median_ms`` is the median of the runs'
median plan times (what the prediction adds shows there). Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from avctl.sim.metrics import after_settle

DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"


def run_file(job: tuple[str, str, str]) -> dict:
    import contextlib
    import io

    import pandas as pd

    from avctl.cli import main

    file, controller, out_root, traffic, sets = job
    out = Path(out_root) / Path(file).stem
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        args = ["run", file, "--controller", controller, "--out", str(out), "--no-figures", "--traffic", traffic]
        code = main(args + [a for kv in sets for a in ("--set", kv)])
    row: dict = {"file": Path(file).stem, "exit": code, "stderr": err.getvalue().strip()[-300:]}
    if code != 0 or not (out / "metrics.json").is_file():
        return row
    metrics = json.loads((out / "metrics.json").read_text())
    several = "planning_problems" in metrics
    first = out / f"problem-{metrics['planning_problems'][0]['planning_problem_id']}" if several else out
    detail = json.loads((first / "metrics.json").read_text())
    trace = pd.read_parquet(first / "trace.parquet")
    from avctl.road.commonroad.reading import open_scenario, start_state_of

    _, problems = open_scenario(Path(file))
    start = start_state_of(
        Path(file), problems.planning_problem_dict[min(problems.planning_problem_dict)].initial_state
    )
    reached = [p["goal_reached"] for p in metrics["planning_problems"]] if several else None
    row.update(
        status=metrics["status"],
        message=detail.get("message", ""),
        goal_reached=all(reached) if reached is not None else metrics.get("goal_reached"),
        ego_at_fault=detail.get("ego_at_fault"),
        collision_with=detail.get("collision_obstacle_type"),
        after_settle_m=after_settle(trace.t_s.to_numpy(), trace.lateral_error_m.to_numpy()),
        start_offset_m=math.hypot(trace.x_m.iloc[0] - start.x_m, trace.y_m.iloc[0] - start.y_m),
        tighter_m=detail.get("path_tighter_than_car_m", 0.0),
        max_speed_mps=float(trace.vx_mps.max()),
        solution_valid=metrics.get("solution_valid"),
        invalid_reason=metrics.get("solution_invalid_reason", ""),
        impossible=metrics.get("solution_impossible", ""),
        feasible=metrics.get("solution_feasible"),
        solution_cost=metrics.get("solution_cost"),
        cost_tr1=metrics.get("cost_tr1"),
        goal_miss_reason=detail.get("goal_miss_reason"),
        traffic=detail.get("traffic"),
        plan_median_ms=detail.get("plan_median_ms"),
        traffic_step_median_ms=detail.get("traffic_step_median_ms"),
        traffic_step_p99_ms=detail.get("traffic_step_p99_ms"),
        traffic_xml=(first / "traffic.xml").is_file(),
    )
    return row


def _median(values: list) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(finite)) if finite else math.nan


FAILURE_CLASSES = ("ours_into_road_user", "road_user_from_behind", "road_user_from_side", "road_boundary",
                   "goal_window", "infeasible", "other")  # fmt: skip


def failure_class(summary_row: dict, runs: list[dict]) -> str:
    """The class of a judged, invalid solution of a file that admits one (:data:`FAILURE_CLASSES`):
    by the first of its runs (planning problems) that collided or missed its goal, else by the
    checker's reason."""
    reason = str(runs[0].get("solution_invalid_reason") or "")
    for m in runs:
        if m.get("status") == "collision":
            if m.get("ego_at_fault"):
                return "ours_into_road_user"
            return "road_user_from_behind" if m.get("collision_from") == "behind" else "road_user_from_side"
    if "lanelet boundaries" in reason:
        return "road_boundary"
    if reason.startswith("Infeasible"):
        return "infeasible"
    if any(m.get("goal_reached") is False for m in runs) or reason.startswith("GoalNotReached"):
        return "goal_window"
    if "CollisionException" in reason:  # the checker's collision that the run's judge did not see
        return "road_user_from_side"
    return "other"


def goal_miss_kind(reason: str) -> str:
    """``goal_miss_reason`` without its particulars (the road user's id, the times)."""
    import re

    return re.sub(r"\s+\d+$", "", reason.split(":")[0].split(" (")[0].strip())


def corpus(folder: Path, traffic: str, sets: list[str], workers: int, controller: str = "e-mpc") -> dict:
    """The corpus's figures (see the module doc), from one batch over ``folder``."""
    import contextlib
    import io

    import pandas as pd

    from avctl.campaign.batch import scenario_files
    from avctl.cli import main as avctl

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "batch"
        argv = ["run", str(folder), "--out", str(out), "--no-figures", "--traffic", traffic, "--workers", str(workers),
                "--controller", controller]  # fmt: skip
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = avctl(argv + [a for kv in sets for a in ("--set", kv)])
        summary = json.loads((out / "summary.json").read_text())
        rows, plans, widened = [], [], 0
        for r in summary["files"]:
            d = out / r["directory"]
            head = json.loads((d / "metrics.json").read_text()) if (d / "metrics.json").is_file() else {}
            dirs = [d / p["directory"] for p in head["planning_problems"]] if "planning_problems" in head else [d]
            runs = [json.loads((x / "metrics.json").read_text()) for x in dirs if (x / "metrics.json").is_file()]
            for x in dirs:
                if (x / "trace.parquet").is_file():
                    plans.append(
                        pd.read_parquet(x / "trace.parquet", columns=["plan_us"]).plan_us.dropna().to_numpy()[1:]
                    )
            widened += sum(int(m.get("plans_widened") or 0) for m in runs)
            rows.append((r, runs))
    admitting = [(r, runs) for r, runs in rows if not r["solution_impossible"] and r["status"] not in
                 ("invalid", "error", "worker-died")]  # fmt: skip
    judged = [(r, runs) for r, runs in admitting if r["solution_valid"] is not None]
    failed: dict[str, list[str]] = {c: [] for c in FAILURE_CLASSES}
    windows: Counter = Counter()
    for r, runs in judged:
        if r["solution_valid"]:
            continue
        kind = failure_class(r, runs)
        failed[kind].append(r["directory"])
        if kind == "goal_window":
            windows[goal_miss_kind(next((m.get("goal_miss_reason") or "" for m in runs if m.get("goal_miss_reason")),
                                        "reached, judged missed"))] += 1  # fmt: skip
    ms = np.concatenate(plans) / 1e3 if plans else np.zeros(0)
    valid = sum(bool(r["solution_valid"]) for r, _ in judged)
    return {
        "corpus": folder.name,
        "traffic": traffic,
        "exit_code": code,
        "files": len(scenario_files([str(folder)])),  # files, and competition folders
        "rows": len(summary["files"]),
        "admitting": len(admitting),
        "admitting_judged": len(judged),
        "valid": valid,
        "valid_share": valid / len(judged) if judged else math.nan,
        "unjudgeable": [r["directory"] for r, _ in admitting if r["solution_unjudgeable"]],
        "impossible": sum(bool(r["solution_impossible"]) for r, _ in rows),
        "not_run": [r["directory"] for r, _ in rows if r["status"] in ("invalid", "error", "worker-died")],
        "timeouts": summary["total"].get("timeouts", []),
        "failures": {c: len(files) for c, files in failed.items()},
        "goal_windows": dict(windows),
        "collisions_ego_at_fault": summary["total"]["collisions_ego_at_fault"],
        "cost_tr1_median": _median([r["cost_tr1"] for r, _ in judged if r["solution_valid"]]),
        "plans": int(ms.size),
        "plan_median_ms": float(np.median(ms)) if ms.size else math.nan,
        "plan_p99_ms": float(np.percentile(ms, 99)) if ms.size else math.nan,
        "plans_widened": widened,
        "wall_s": summary["total"]["wall_s"],
        "failed_files": {c: files for c, files in failed.items() if files},
        "stderr_warnings_unnamed": [
            line for line in err.getvalue().splitlines() if line.startswith("avctl: warning:") and line.count(":") < 3
        ],  # fmt: skip
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", type=Path, default=DEFAULT_FOLDER)
    ap.add_argument("--corpus", type=Path, metavar="DIR", help="run DIR as one batch and measure it (see the doc)")
    ap.add_argument("--controller", default="e-mpc")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--traffic", choices=("recorded", "sumo"), default="recorded")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting for every run")
    ap.add_argument("--markdown", action="store_true", help="print the README's table")
    args = ap.parse_args()
    if args.corpus is not None:
        figures = corpus(args.corpus, args.traffic, args.set, args.workers, args.controller)
        if args.markdown:
            print("| class | files |\n|---|---|")
            for c, files in figures["failed_files"].items():
                print(f"| {c} | {len(files)}: {', '.join(files)} |")
        print(json.dumps(figures))
        return
    files = sorted(str(p) for p in args.folder.glob("*.xml"))
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(run_file, [(f, args.controller, tmp, args.traffic, args.set) for f in files], chunksize=1))
    for r in rows:
        if r["exit"] != 0:
            print(f"{r['file']}: exit {r['exit']}: {r['stderr']}", file=sys.stderr)
    if args.markdown:
        print("| scenario | status | goal | valid solution | after settle [m] | note |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            if r["exit"] != 0:
                print(f"| {r['file']} | exit {r['exit']} | | | | {r['stderr'][:60]} |")
                continue
            goal = {True: "reached", False: "missed", None: "-"}[r["goal_reached"]]
            note = r["message"] if r["status"] != "ok" else ""
            settle = f"{r['after_settle_m']:.3f}" if math.isfinite(r["after_settle_m"]) else "(ended before)"
            valid = "yes" if r["solution_valid"] else f"no ({r['invalid_reason'].split(':')[0]})"
            valid += "; none can be" if r["impossible"] else ""
            print(f"| {r['file']} | {r['status']} | {goal} | {valid} | {settle} | {note} |")
    done = [r for r in rows if r["exit"] == 0]
    settle = np.array([r["after_settle_m"] for r in done if np.isfinite(r["after_settle_m"])])
    collisions = [r for r in done if r["status"] == "collision"]
    plans = [r["plan_median_ms"] for r in done if r.get("plan_median_ms") is not None]
    cosim = {}
    if args.traffic == "sumo":
        step = [r["traffic_step_median_ms"] for r in done if r.get("traffic_step_median_ms") is not None]
        p99 = [r["traffic_step_p99_ms"] for r in done if r.get("traffic_step_p99_ms") is not None]
        cosim = {
            "traffic_step_median_ms": float(np.median(step)) if step else math.nan,
            "traffic_step_p99_ms": max(p99, default=math.nan),
            "traffic_fallbacks": [r["file"] for r in done if r.get("traffic") != "sumo"],
            "traffic_xml_written": sum(bool(r.get("traffic_xml")) for r in done),
        }
    print(
        json.dumps(
            {
                "scenarios": len(rows),
                "traffic": args.traffic,
                **cosim,
                "controller": args.controller,
                "exit_nonzero": sum(r["exit"] != 0 for r in rows),
                "runs_ok": sum(r.get("status") == "ok" for r in done),
                "collisions": len(collisions),
                "collisions_ego_at_fault": sum(bool(r["ego_at_fault"]) for r in collisions),
                "goals_reached": sum(r["goal_reached"] is True for r in done),
                "goals_total": sum(r["goal_reached"] is not None for r in done),
                "settled_runs": int(settle.size),
                "median_after_settle_m": float(np.median(settle)) if settle.size else math.nan,
                "p90_after_settle_m": float(np.percentile(settle, 90)) if settle.size else math.nan,
                "start_offset_max_m": max((r["start_offset_m"] for r in done), default=math.nan),
                "solutions_valid": sum(bool(r["solution_valid"]) for r in done),
                "solutions_impossible": {r["file"]: r["impossible"] for r in done if r["impossible"]},
                "solutions_valid_of_possible": [
                    sum(bool(r["solution_valid"]) for r in done),
                    sum(not r["impossible"] for r in done),
                ],
                "solutions_infeasible": sorted(r["file"] for r in done if r["feasible"] is False),
                "solution_cost_median": _median([r["solution_cost"] for r in done if r["solution_valid"]]),
                "cost_tr1_median": _median([r["cost_tr1"] for r in done if r["solution_valid"]]),
                "goal_miss_reasons": {r["file"]: r["goal_miss_reason"] for r in done if r["goal_miss_reason"]},
                "plan_median_ms": float(np.median(plans)) if plans else math.nan,
                "invalid_reasons": dict(
                    Counter(r["invalid_reason"].split(":")[0] for r in done if r["solution_valid"] is False)
                ),
                "statuses": {r["file"]: r.get("status", f"exit {r['exit']}") for r in rows},
            }
        )
    )


if __name__ == "__main__":
    main()
