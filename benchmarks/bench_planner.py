"""The planners on every CommonRoad file in a folder, as a user runs them: ``avctl run FILE.xml
--planner NAME`` (the E-MPC tracking), judged by CommonRoad's own checker.

Usage: ``python benchmarks/bench_planner.py [FOLDER] [--planners frenet,lane,reactive]
[--workers N] [--markdown] [--benchmark KS1:TR1]`` (default folder ``../shared/data/commonroad/``;
``--benchmark`` runs every planner in a CommonRoad benchmark's setting, ``commonroad.benchmark``:
the competition's KS1:TR1 declares the Ford Escort's kinematic single-track model, ranked by TR1). For each planner:
``solutions_valid`` (``valid_solution`` accepts ``solution.xml``), ``goals``, ``collisions`` (and
those with the ego at fault), the time per plan over every plan of every file (``plan_median_ms``,
``plan_p99_ms``; the first plan of a run, which loads the compiled kernels, left out) and the
whole runs' real-time factor (simulated time over wall time, re-planning included), the files
whose solution fails the checker's feasibility test (``solutions_infeasible``), and the medians over
the valid solutions of their costs by ``commonroad_dc.costs`` (``solution_cost_median`` for the
solution's own cost function, ``cost_tr1_median``, ``cost_wx1_median``, ``cost_sm1_median``). The
first planner's figures head the last line's JSON (the targets: plan median <= 5 ms, p99 <= 20 ms,
runs at >= 50x real time); ``by_planner`` holds each. With the reactive planner among them,
``cost_ratio_vs_reactive`` is the median over the files both solve of the first planner's cost
over the reactive planner's, for TR1, WX1 and SM1 (the targets: TR1 <= 0.8, the others <= 1).
Runs one file at a time per worker: pass ``--workers 1`` on a loaded machine for clean timings.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"
PEER_BUDGET_S = 5.0
"""The reactive planner's time budget per plan [s] (ours: ``planning.budget_s``, 0.5 s): it plans
in pure Python, 0.1-5 s a plan; past the budget the loop drives the last plan or brakes."""


def run_file(job: tuple[str, str, str, str | None]) -> dict:
    import contextlib
    import io

    import pandas as pd

    from avctl.cli import main

    file, planner, out_root, benchmark = job
    out = Path(out_root) / planner / Path(file).stem
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        extra = ["--set", f"planning.budget_s={PEER_BUDGET_S}"] if planner == "reactive" else []
        extra += ["--set", f"commonroad.benchmark={benchmark}"] if benchmark else []
        code = main(["run", file, "--planner", planner, "--out", str(out), "--no-figures", *extra])
    row: dict = {"file": Path(file).stem, "planner": planner, "exit": code, "stderr": err.getvalue().strip()[-300:]}
    if code != 0 or not (out / "metrics.json").is_file():
        return row
    summary = json.loads((out / "metrics.json").read_text())
    first = json.loads(((out / summary["planning_problems"][0]["directory"]) if "planning_problems" in summary
                        else out).joinpath("metrics.json").read_text())  # fmt: skip
    dirs = [out / p["directory"] for p in summary["planning_problems"]] if "planning_problems" in summary else [out]
    runs = [json.loads((d / "metrics.json").read_text()) for d in dirs]
    traces = [pd.read_parquet(d / "trace.parquet") for d in dirs]
    plan_ms = np.concatenate([tr.plan_us.dropna().to_numpy()[1:] / 1e3 for tr in traces])
    row.update(
        solution_valid=bool(summary.get("solution_valid")),
        invalid_reason=str(summary.get("solution_invalid_reason", "")).split(":")[0],
        goal_reached=all(bool(m.get("goal_reached")) for m in runs),
        collision=any(m["status"] == "collision" for m in runs),
        ego_at_fault=any(bool(m.get("ego_at_fault")) for m in runs),
        status=summary["status"],
        plan_ms=plan_ms.tolist(),
        sim_s=sum(m["sim_time_s"] for m in runs),
        wall_s=sum(m["wall_time_s"] for m in runs if m.get("wall_time_s") is not None),
        fallbacks=sum(int(m.get("plan_fallbacks", 0)) for m in runs),
        failures=sum(int(m.get("plan_failures", 0)) for m in runs),
        feasible=first.get("solution_feasible"),
        solution_cost=first.get("solution_cost"),
        cost_tr1=first.get("cost_tr1"),
        costs=_costs(file, out / "solution.xml"),
    )
    return row


RANKED = ("TR1", "WX1", "SM1")
"""The cost functions the planners are compared by (``commonroad_dc.costs``): the 2023-2024
competition's, and two of the benchmark's."""


def _costs(file: str, solution_xml: Path) -> dict[str, float]:
    """The solution's cost for each of ``RANKED`` (NaN where the evaluator fails on it)."""
    if not solution_xml.is_file():
        return {}
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad.common.solution import CommonRoadSolutionReader

    from avctl.report.commonroad_verdict import solution_costs

    cr, problems = CommonRoadFileReader(file).open()
    return solution_costs(cr, problems, CommonRoadSolutionReader.open(str(solution_xml)), RANKED)


def _median(values: list) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(finite)) if finite else math.nan


def cost_ratios(ours: list[dict], theirs: list[dict]) -> dict:
    """Per cost function of ``RANKED``, the median over the files both planners solve (a valid
    solution with a cost) of our cost over theirs, and how many files that is."""
    mine = {r["file"]: r for r in ours if r["exit"] == 0 and r["solution_valid"]}
    peer = {r["file"]: r for r in theirs if r["exit"] == 0 and r["solution_valid"]}
    both = sorted(set(mine) & set(peer))
    out: dict = {"files_both_valid": both}
    for name in RANKED:
        ratios = [mine[f]["costs"].get(name, math.nan) / peer[f]["costs"].get(name, math.nan) for f in both]
        out[name] = _median(ratios)
    return out


def figures(rows: list[dict]) -> dict:
    done = [r for r in rows if r["exit"] == 0]
    ms = np.concatenate([np.asarray(r["plan_ms"], dtype=float) for r in done]) if done else np.zeros(0)
    sim = sum(r["sim_s"] for r in done)
    wall = sum(r["wall_s"] for r in done)
    return {
        "files": len(rows),
        "exit_nonzero": sum(r["exit"] != 0 for r in rows),
        "solutions_valid": sum(r["solution_valid"] for r in done),
        "goals_reached": sum(r["goal_reached"] for r in done),
        "collisions": sum(r["collision"] for r in done),
        "collisions_ego_at_fault": sum(r["ego_at_fault"] for r in done),
        "plans": int(ms.size),
        "plan_median_ms": float(np.median(ms)) if ms.size else math.nan,
        "plan_p99_ms": float(np.percentile(ms, 99)) if ms.size else math.nan,
        "real_time_factor": sim / wall if wall > 0 else math.nan,
        "plan_fallbacks": sum(r["fallbacks"] for r in done),
        "plan_failures": sum(r["failures"] for r in done),
        "solutions_infeasible": sorted(r["file"] for r in done if r["feasible"] is False),
        # Over the valid solutions (the ones the benchmark ranks): the declared cost, TR1, and each
        # of RANKED.
        "solution_cost_median": _median([r["solution_cost"] for r in done if r["solution_valid"]]),
        "cost_tr1_median": _median([r["cost_tr1"] for r in done if r["solution_valid"]]),
        **{
            f"cost_{k.lower()}_median": _median([r["costs"].get(k) for r in done if r["solution_valid"]])
            for k in RANKED[1:]
        },  # fmt: skip
        "valid_files": sorted(r["file"] for r in done if r["solution_valid"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", type=Path, default=DEFAULT_FOLDER)
    ap.add_argument("--planners", default="frenet,lane,reactive")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--markdown", action="store_true", help="print the docs' table")
    ap.add_argument("--benchmark", metavar="ID", help="a CommonRoad benchmark's setting for every run, e.g. KS1:TR1")
    args = ap.parse_args()
    if args.benchmark:
        from avctl.settings.commonroad import parse_benchmark

        try:
            parse_benchmark(args.benchmark)
        except ValueError as exc:
            ap.error(str(exc))
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    if "reactive" in planners and importlib.util.find_spec("commonroad_rp") is None:
        print("reactive: not installed (pip install 'avctl[reactive]'): left out", file=sys.stderr)
        planners.remove("reactive")
    files = sorted(str(p) for p in args.folder.glob("*.xml"))
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(max_workers=args.workers) as pool:
        jobs = [(f, p, tmp, args.benchmark) for p in planners for f in files]
        rows = list(pool.map(run_file, jobs, chunksize=1))
    for r in rows:
        if r["exit"] != 0:
            print(f"{r['planner']} {r['file']}: exit {r['exit']}: {r['stderr']}", file=sys.stderr)
    by = {p: figures([r for r in rows if r["planner"] == p]) for p in planners}
    if args.markdown:
        print("| planner | valid solutions | goals reached | collisions (ego at fault) | plan median / p99 [ms] "
              "| real-time factor |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for p, f in by.items():
            print(f"| {p} | {f['solutions_valid']} of {f['files']} | {f['goals_reached']} | {f['collisions']} "
                  f"({f['collisions_ego_at_fault']}) | {f['plan_median_ms']:.3g} / {f['plan_p99_ms']:.3g} "
                  f"| {f['real_time_factor']:.3g} |")  # fmt: skip
        print()
        print("| file | " + " | ".join(planners) + " |")
        print("|---|" + "---|" * len(planners))
        for f in files:
            cells = []
            for p in planners:
                r = next(x for x in rows if x["planner"] == p and x["file"] == Path(f).stem)
                if r["exit"] != 0:
                    cells.append(f"exit {r['exit']}")
                    continue
                cell = "valid" if r["solution_valid"] else f"invalid ({r['invalid_reason']})"
                cells.append(cell + ("" if r["goal_reached"] else ", goal missed"))
            print(f"| {Path(f).stem} | " + " | ".join(cells) + " |")
    first = by[planners[0]]
    peer = {}
    if "reactive" in by and planners[0] != "reactive":
        theirs = by["reactive"]
        ratios = cost_ratios([r for r in rows if r["planner"] == planners[0]],
                             [r for r in rows if r["planner"] == "reactive"])  # fmt: skip
        peer = {"valid_more_than_reactive": first["solutions_valid"] - theirs["solutions_valid"],
                "plan_median_speedup_vs_reactive": theirs["plan_median_ms"] / first["plan_median_ms"],
                "cost_ratio_vs_reactive": ratios}  # fmt: skip
    print(json.dumps({"planner": planners[0], "benchmark": args.benchmark,
                      **{k: v for k, v in first.items() if k != "valid_files"}, **peer, "by_planner": by}))  # fmt: skip


if __name__ == "__main__":
    main()
