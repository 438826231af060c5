"""The paper's open question, side by side: the coordinated pair (E-MPC steering, PID pedals) and
the joint LPV-MPC (``joint-mpc``) on the same plant and settings.

Per controller, one row:

* both paper runs (dry): lateral MSE and max, speed MSE against the plan, jerk RMS, pedal
  reversals, energy;
* the general trajectory on friction 0.5, 0.6, 0.8 and 1.0, none of them told (``nominal.mu`` stays
  1): the largest cross-track error, and the largest after the first bend (24 s);
* the robustness suite (``bench_robustness.py``'s cases, the truth hidden): failed runs, the worst
  settled error;
* the CommonRoad dev files (``--commonroad``, default ``../shared/data/commonroad``): valid
  solutions, goals, and the arrival-window timing error (how far outside its goal's time window a
  car arrived, 0 inside; the median over the files with a window).

Both controllers' speed planners re-plan on the friction estimate (``SpeedControl.plan_with``).
The joint MPC's estimate reads the road from the curve of each axle's recent forces and slips
(``friction.observation = "curve"``) and plans on the lowest friction the road has shown
(``friction.planning_memory_s``); both are on for every controller by default (issue 47). The row
``e-mpc-no-estimate`` runs the pair with both off (``"point"``, memory 0), as it ran before: what
the estimate buys on a road the controller is not told of.

Usage: ``python benchmarks/bench_joint.py [--workers N] [--quick] [--commonroad DIR]``. Last line:
JSON, ``{"rows": {row: {...}}, "ratios": {joint over the pair (e-mpc)}}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_commonroad  # noqa: E402
import bench_robustness  # noqa: E402

CONTROLLERS = {"e-mpc": ("e-mpc", ()),
               "e-mpc-no-estimate": ("e-mpc", ("friction.planning_memory_s=0", "friction.observation='point'")),
               "joint-mpc": ("joint-mpc", ())}  # fmt: skip
"""Each row: its controller and the settings it runs with."""
FRICTIONS = (0.5, 0.6, 0.8, 1.0)
FIRST_BEND_END_S = 24.0
"""The general run's first sharp bend ends here: on a road it was not told of, the first bend
comes before the tyres have shown the friction; what follows says what was learnt from it."""
PAPER_METRICS = ("lateral_mse_m2", "lateral_max_abs_m", "speed_mse_mps2", "longitudinal_jerk_rms_mps3",
                 "pedal_reversals", "energy_wh")  # fmt: skip


def closed_loop(job: tuple[str, str, tuple[str, ...]]) -> dict:
    import warnings

    warnings.filterwarnings("ignore")
    from avctl.sim.loop import run

    scenario, row, overrides = job
    controller, own = CONTROLLERS[row]
    r = run(scenario, controller, None, [*own, *overrides], 0)
    tr = r.trace
    later = np.abs(tr.lateral_error_m.to_numpy()[tr.t_s.to_numpy() >= FIRST_BEND_END_S])
    return {
        "status": r.status,
        **{k: float(r.metrics[k]) for k in PAPER_METRICS},
        "step_us": r.metrics["mpc_step_median_us"],
        "after_first_bend_m": float(later.max()) if later.size else math.nan,
    }


def robustness_case(job: tuple[bench_robustness.Case, str]) -> bench_robustness.Outcome:
    """A robustness case under a row's controller (its settings already in the case)."""
    case, row = job
    out = bench_robustness.run_one((case, CONTROLLERS[row][0]))
    out.controller = row
    return out


def timing_error(file: str, row: dict, t_goal: float | None) -> float | None:
    """How far outside the goal's time window the car arrived [s] (0 inside; None without a window
    or an arrival)."""
    from avctl.road.commonroad import load_commonroad

    if not row.get("goal_reached") or t_goal is None:
        return None
    goal = load_commonroad(file).goal
    if goal is None or not math.isfinite(goal.time_s[1]):
        return None
    lo, hi = goal.time_s
    return max(lo - t_goal, t_goal - hi, 0.0)


def dev_file(job: tuple[str, str, str]) -> dict:
    file, name, tmp = job
    controller, own = CONTROLLERS[name]
    row = bench_commonroad.run_file((file, controller, tmp, "recorded", list(own)))
    out = Path(tmp) / Path(file).stem / "metrics.json"
    metrics = json.loads(out.read_text()) if out.is_file() else {}
    # One planning problem: its arrival against its window (several run one after another).
    single = "planning_problems" not in metrics
    row["timing_error_s"] = timing_error(file, row, metrics.get("time_to_goal_s")) if single else None
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="fewer robustness cases and dev files")
    ap.add_argument("--commonroad", type=Path, default=bench_robustness.DEFAULT_COMMONROAD)
    args = ap.parse_args()
    rows: dict[str, dict] = {c: {} for c in CONTROLLERS}
    files = sorted(str(f) for f in args.commonroad.glob("*.xml")) if args.commonroad.is_dir() else []
    files = files[:4] if args.quick else files
    cases = bench_robustness.cases(args.commonroad if args.commonroad.is_dir() else None, quick=args.quick)
    with ProcessPoolExecutor(args.workers) as pool, tempfile.TemporaryDirectory() as tmp:
        paper = [(s, c, ()) for s in ("paper-lane-change", "paper-general") for c in CONTROLLERS]
        wet = [("paper-general", c, (f"scenario.mu={mu}",)) for mu in FRICTIONS for c in CONTROLLERS]
        loops = list(pool.map(closed_loop, paper + wet))
        robust_jobs = [(dataclasses.replace(case, overrides=(*case.overrides, *CONTROLLERS[c][1])), c)
                       for case in cases for c in CONTROLLERS]  # fmt: skip
        robust = list(pool.map(robustness_case, robust_jobs))
        dev = list(pool.map(dev_file, [(f, c, str(Path(tmp) / c)) for f in files for c in CONTROLLERS]))
    for (scenario, controller, overrides), out in zip(paper + wet, loops, strict=True):
        row = rows[controller]
        if not overrides:
            short = "lane_change" if scenario == "paper-lane-change" else "general"
            row.update({f"{short}_{k}": out[k] for k in PAPER_METRICS})
            row[f"{short}_status"] = out["status"]
            row[f"{short}_mpc_step_median_us"] = out["step_us"]
        else:
            mu = overrides[0].split("=")[1]
            row[f"general_mu{mu}_lateral_max_m"] = out["lateral_max_abs_m"]
            row[f"general_mu{mu}_after_first_bend_m"] = out["after_first_bend_m"]
            row[f"general_mu{mu}_status"] = out["status"]
    for o in robust:
        row = rows[o.controller]
        row.setdefault("robustness_failed_runs", [])
        if o.status not in bench_robustness.DONE:
            row["robustness_failed_runs"].append(f"{o.case}: {o.status}")
        if "ISO" not in o.case and math.isfinite(o.after_settle_m):
            row["robustness_worst_after_settle_m"] = max(
                row.get("robustness_worst_after_settle_m", 0.0), o.after_settle_m
            )
    for r, (_, controller) in zip(dev, [(f, c) for f in files for c in CONTROLLERS], strict=True):
        row = rows[controller]
        row["dev_files"] = row.get("dev_files", 0) + 1
        row["dev_exit_nonzero"] = row.get("dev_exit_nonzero", 0) + (r["exit"] != 0)
        row["dev_solutions_valid"] = row.get("dev_solutions_valid", 0) + bool(r.get("solution_valid"))
        row["dev_goals_reached"] = row.get("dev_goals_reached", 0) + bool(r.get("goal_reached"))
        if r.get("timing_error_s") is not None:
            row.setdefault("_timing", []).append(r["timing_error_s"])
    for row in rows.values():
        timing = row.pop("_timing", [])
        row["dev_timing_error_median_s"] = float(np.median(timing)) if timing else None
        row["dev_timing_error_max_s"] = float(np.max(timing)) if timing else None
    pair, joint = rows["e-mpc"], rows["joint-mpc"]
    ratios = {k: joint[k] / pair[k] for k in pair if isinstance(pair[k], float) and pair[k] and k in joint
              and not k.endswith("_status") and isinstance(joint[k], float)}  # fmt: skip
    for name, row in rows.items():
        print(name, json.dumps(row), file=sys.stderr)
    print(json.dumps({"rows": rows, "ratios": ratios}))


if __name__ == "__main__":
    main()
