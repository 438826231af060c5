"""Robustness suite: every controller on cases nobody tuned it for, never told the truth.

The controllers are designed on the nominal car (``[nominal]``, the paper's sedan or the CommonRoad
car's data sheet) and assume a dry road (``nominal.mu = 1``); each case changes the truth only:

* the paper's lane change on a road of mu 0.5, and with the car 30 % heavier;
* the real CommonRoad scenarios in a folder (default ``../shared/data/commonroad/``): their roads,
  starts and speeds, without their traffic (``bench_commonroad.py`` runs that);
* a 6 m radius junction turn and a 10 m radius S-bend, at the speed the planner allows;
* a 1 m initial offset on a straight road at 1, 5, 15 and 30 m/s;
* ISO 3888-1 and 3888-2 at their standard speeds, on our plant and on commonroad-mb (3888-2 at mu 0.8);
* the lane change with sensor noise, seeds 0-7.

``after_settle`` is the largest |cross-track error| after the first 3 s, or after the initial offset
has halved, whichever is later. ``worst_after_settle_m`` takes the worst over the non-ISO cases,
except the paths that turn tighter than the car can (listed in ``excepted``).

Usage: ``python benchmarks/bench_robustness.py [--markdown] [--workers N] [--commonroad DIR]
[--controllers e-mpc,mpc] [--quick] [--set section.key=value ...]``; ``--set`` applies over every
case (a candidate setting measured on the whole suite). Last line: JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CONTROLLERS = ("e-mpc", "mpc", "lqr", "stanley", "pure-pursuit")
DONE = ("ok", "road-end")
"""Statuses of a run that drove its road to its end (a CommonRoad road ends where its map does:
the car stops before it, ``road-end`` when a goal was not on its way)."""
DEFAULT_COMMONROAD = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str
    overrides: tuple[str, ...] = ()
    seed: int = 0
    iso: bool = False


@dataclass
class Outcome:
    case: str
    controller: str
    status: str
    message: str
    after_settle_m: float
    max_abs_m: float
    cones_hit: int | None
    tight: list = field(default_factory=list)
    """Stretches of the path tighter than the car's turning radius: (s0, s1, radius)."""


def cases(commonroad: Path | None, quick: bool = False) -> list[Case]:
    out = [
        Case("lane change, mu 0.5", "paper-lane-change", ("scenario.mu=0.5",)),
        Case("lane change, mass +30%", "paper-lane-change", ("vehicle.mass_kg=2047.5",)),
        Case("junction turn 6 m", "junction-turn", ("scenario.radius_m=6",)),
        Case("S-bend 10 m", "s-bend", ("scenario.radius_m=10",)),
    ]
    for v in (1, 5, 15, 30):
        out.append(
            Case(
                f"1 m offset at {v} m/s",
                "straight",
                (
                    f"scenario.speed_kph={v * 3.6:g}",
                    "scenario.lateral_offset_m=1.0",
                    f"scenario.duration_s={_offset_run_s(v)}",
                ),
            )
        )
    # A car far off its lane at speed (a lane change aborted, a re-localisation).
    out.append(
        Case(
            "2 m offset at 25 m/s",
            "straight",
            ("scenario.speed_kph=90", "scenario.lateral_offset_m=2.0", f"scenario.duration_s={_offset_run_s(25)}"),
        )
    )
    for plant in ("avctl", "commonroad-mb"):
        out.append(Case(f"ISO 3888-1, {plant}", "iso3888-1", (f"run.plant={plant}",), iso=True))
        out.append(Case(f"ISO 3888-2, {plant}", "iso3888-2", (f"run.plant={plant}", "scenario.mu=0.8"), iso=True))
    for seed in range(2 if quick else 8):
        out.append(Case(f"lane change, noise seed {seed}", "paper-lane-change", ("plant.noise=true",), seed=seed))
    if commonroad is not None and commonroad.is_dir():
        files = sorted(commonroad.glob("*.xml"))
        # Their roads, starts and speeds; their traffic is bench_commonroad.py's concern: recorded
        # road users do not react to a car that drives differently from the recorded one. The map's
        # route tracked as it is (the lane planner): the controller's test, not the planner's.
        # At the nominal car's own limits: the declared CommonRoad car is the solution's business.
        no_traffic = ("follow.enabled=false", "sim.judge_collisions=false", "sim.end_at_goal=false", "run.planner=lane",
                      "commonroad.keep_declared_limits=false")  # fmt: skip
        out += [Case(f.stem, str(f), no_traffic) for f in (files[:3] if quick else files)]
    return out


def _offset_run_s(v: float) -> float:
    """Long enough to settle: 20 s, or 150 m of road at speed, whichever is shorter (at least 12 s)."""
    return max(12.0, min(20.0, 150.0 / v))


def run_one(job: tuple[Case, str]) -> Outcome:
    import warnings

    warnings.filterwarnings("ignore")
    from avctl.sim.loop import run

    case, controller = job
    try:
        res = run(case.scenario, controller, None, list(case.overrides), case.seed)
    except Exception as exc:  # noqa: BLE001 - a crash is a result here
        return Outcome(case.name, controller, "error", f"{type(exc).__name__}: {exc}", math.nan, math.nan, None)
    tr = res.trace
    e = tr.lateral_error_m.to_numpy()
    car = res.config["vehicle"]
    turning_radius = (car["cg_to_front_axle_m"] + car["cg_to_rear_axle_m"]) / math.tan(car["steer_max_rad"])
    tight = res.extras["scenario"].path.tighter_than(turning_radius)
    cones = res.metrics.get("cones_hit")
    return Outcome(
        case.name,
        controller,
        res.status,
        res.message,
        res.metrics["lateral_max_after_settle_m"],
        float(np.max(np.abs(e))) if e.size else math.nan,
        None if cones is None else int(cones),
        tight,
    )


def cell(o: Outcome) -> str:
    if o.status not in DONE:
        text = o.status
    else:
        text = f"{o.after_settle_m:.2g}" if math.isfinite(o.after_settle_m) else f"({o.max_abs_m:.2g}, ended early)"
    if o.cones_hit:
        text += f" ({o.cones_hit} cones)"
    return text


def markdown(outcomes: list[Outcome], controllers: tuple[str, ...]) -> str:
    by = {(o.case, o.controller): o for o in outcomes}
    names = list(dict.fromkeys(o.case for o in outcomes))
    lines = ["| case | " + " | ".join(controllers) + " |", "|---|" + "---|" * len(controllers)]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(cell(by[(n, c)]) for c in controllers) + " |")
    return "\n".join(lines)


def summary(all_cases: list[Case], outcomes: list[Outcome], controllers: tuple[str, ...]) -> dict:
    iso = {c.name for c in all_cases if c.iso}
    excepted = sorted({o.case for o in outcomes if o.tight})
    worst: dict[str, float] = {}
    for c in controllers:
        vals = [
            o.after_settle_m
            for o in outcomes
            if o.controller == c
            and o.case not in iso
            and o.case not in excepted
            and o.status in DONE
            and math.isfinite(o.after_settle_m)
        ]
        worst[c] = float(max(vals)) if vals else math.nan
    failed = [f"{o.case}/{o.controller}" for o in outcomes if o.status not in DONE]
    return {
        "cases": len(all_cases),
        "runs": len(outcomes),
        "failed_runs": failed,
        "worst_after_settle_m": worst,
        "excepted": {n: [o.tight for o in outcomes if o.case == n][0] for n in excepted},
        "iso_cones_hit": {f"{o.case}/{o.controller}": o.cones_hit for o in outcomes if o.case in iso},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--markdown", action="store_true", help="print the README's table")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--commonroad", type=Path, default=DEFAULT_COMMONROAD)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--quick", action="store_true", help="fewer noise seeds and CommonRoad files")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an override for every case")
    args = ap.parse_args()
    controllers = tuple(args.controllers.split(","))
    all_cases = [
        dataclasses.replace(c, overrides=c.overrides + tuple(args.set)) for c in cases(args.commonroad, args.quick)
    ]
    jobs = [(c, k) for c in all_cases for k in controllers]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        outcomes = list(pool.map(run_one, jobs, chunksize=1))
    for o in outcomes:
        if o.status not in DONE:
            print(f"{o.case}/{o.controller}: {o.status}: {o.message}", file=sys.stderr)
    if args.markdown:
        print(markdown(outcomes, controllers))
    print(json.dumps(summary(all_cases, outcomes, controllers)))


if __name__ == "__main__":
    main()
