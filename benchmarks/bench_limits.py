"""Beyond the limit: the coordinated pair (``e-mpc``, ``mpc``) and the joint MPC (``joint-mpc``) on a
grid of manoeuvres, frictions, masses and winds, the truth hidden from every controller.

The grid:

* manoeuvres: ISO 3888-1 (80 km/h) and 3888-2 (70 km/h) with their cones, the Falcone double lane
  change (54 km/h), the 50 m circle at 70 km/h, both paper runs;
* the road's friction 1.0, 0.8, 0.6, 0.5, 0.4 (``scenario.mu``; ``nominal.mu`` stays 1);
* the car's mass nominal and +30 % (``vehicle.mass_kg``; the controller keeps the nominal car);
* the wind x1 and x2 (``scenario.wind_scale``): the paper runs' own wind; on the calm manoeuvres a
  steady crosswind of ``CROSSWIND_KPH`` from the left (``scenario.crosswind_kph``).

Per case and controller: the status, the largest cross-track error, the cones hit on the ISO
tracks, the time to finish (a run that ends early has none). ``joint_worse`` lists the cases where
the joint MPC's largest error is over both 1.1x the better pair controller's and 0.05 m;
``pair_ok_joint_not`` the cases where a pair controller ends ``ok`` and the joint MPC does not.

Usage: ``python benchmarks/bench_limits.py [--workers N] [--quick] [--markdown] [--plot DIR]
[--outcomes FILE] [--set section.key=value ...]``. ``--plot`` writes one figure per manoeuvre (the largest error
against friction, a panel per mass and wind); ``--markdown`` prints the worst five cases per
controller, of all runs and of those that ended ``ok``. Last line: JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

CONTROLLERS = ("e-mpc", "mpc", "joint-mpc")
PAIR = ("e-mpc", "mpc")
JOINT = "joint-mpc"
MANOEUVRES: dict[str, tuple[str, tuple[str, ...]]] = {
    "ISO 3888-1": ("iso3888-1", ()),
    "ISO 3888-2": ("iso3888-2", ()),
    "Falcone DLC": ("falcone-dlc", ()),
    "circle 70 km/h": ("circle", ("scenario.speed_kph=70",)),
    "lane change": ("paper-lane-change", ()),
    "general": ("paper-general", ()),
}
"""Each manoeuvre: its scenario and the options it runs with."""
WINDY = ("paper-lane-change", "paper-general")
"""The scenarios with a wind of their own (the paper's); the others get the crosswind."""
CROSSWIND_KPH = 36.0
"""The calm manoeuvres' wind at x1 [km/h]: the middle of the paper's 5-15 m/s."""
FRICTIONS = (1.0, 0.8, 0.6, 0.5, 0.4)
MASS_SCALES = (1.0, 1.3)
WIND_SCALES = (1.0, 2.0)
WORSE_RATIO, WORSE_ABS_M = 1.1, 0.05
"""The joint MPC is worse in a case where its largest error is over both this share of the better
pair controller's and this much [m]."""


@dataclass(frozen=True)
class Case:
    manoeuvre: str
    mu: float
    mass_scale: float
    wind_scale: float

    @property
    def name(self) -> str:
        return f"{self.manoeuvre}, mu {self.mu:g}, mass x{self.mass_scale:g}, wind x{self.wind_scale:g}"

    def overrides(self, nominal_mass_kg: float) -> list[str]:
        scenario, own = MANOEUVRES[self.manoeuvre]
        wind = [] if scenario in WINDY else [f"scenario.crosswind_kph={CROSSWIND_KPH:g}"]
        return [*own, *wind, f"scenario.mu={self.mu:g}", f"scenario.wind_scale={self.wind_scale:g}",
                f"vehicle.mass_kg={nominal_mass_kg * self.mass_scale:.6g}"]  # fmt: skip


@dataclass
class Outcome:
    case: str
    controller: str
    status: str
    message: str
    lateral_max_m: float
    cones_hit: int | None
    finish_s: float
    """The time the run took to its end [s]; NaN when it ended early (lost control, off the path)."""


def grid(quick: bool = False) -> list[Case]:
    if quick:
        return [Case(m, mu, 1.0, 1.0) for m in MANOEUVRES for mu in (1.0, 0.6, 0.4)]
    return [Case(*c) for c in itertools.product(MANOEUVRES, FRICTIONS, MASS_SCALES, WIND_SCALES)]


def run_one(job: tuple[Case, str, tuple[str, ...]]) -> Outcome:
    import warnings

    warnings.filterwarnings("ignore")
    from avctl.api import load_config
    from avctl.sim.loop import run

    case, controller, extra = job
    overrides = [*case.overrides(load_config().vehicle.mass_kg), *extra]
    try:
        res = run(MANOEUVRES[case.manoeuvre][0], controller, None, overrides, 0)
    except Exception as exc:  # noqa: BLE001 - a crash is a result here
        return Outcome(case.name, controller, "error", f"{type(exc).__name__}: {exc}", math.nan, None, math.nan)
    cones = res.metrics.get("cones_hit")
    return Outcome(
        case.name,
        controller,
        res.status,
        res.message,
        float(res.metrics["lateral_max_abs_m"]),
        None if cones is None else int(cones),
        float(res.metrics["sim_time_s"]) if res.status == "ok" else math.nan,
    )


def _error(o: Outcome) -> float:
    """The largest error, a crashed run's worst of all."""
    return o.lateral_max_m if math.isfinite(o.lateral_max_m) else math.inf


def joint_worse(by: dict[tuple[str, str], Outcome], cases: list[str]) -> list[str]:
    out = []
    for c in cases:
        best_pair = min(_error(by[(c, p)]) for p in PAIR)
        joint = _error(by[(c, JOINT)])
        if joint > WORSE_RATIO * best_pair and joint > WORSE_ABS_M:
            out.append(c)
    return out


def pair_ok_joint_not(by: dict[tuple[str, str], Outcome], cases: list[str]) -> list[str]:
    return [c for c in cases if by[(c, JOINT)].status != "ok" and any(by[(c, p)].status == "ok" for p in PAIR)]


def summary(outcomes: list[Outcome], controllers: tuple[str, ...] = CONTROLLERS) -> dict:
    by = {(o.case, o.controller): o for o in outcomes}
    cases = list(dict.fromkeys(o.case for o in outcomes))
    compared = set(controllers) >= {JOINT, *PAIR}
    medians = {}
    for c in controllers:
        mine = [o for o in outcomes if o.controller == c]
        finish = [o.finish_s for o in mine if math.isfinite(o.finish_s)]
        medians[c] = {
            "lateral_max_m": float(np.median([_error(o) for o in mine])),
            "finish_s": float(np.median(finish)) if finish else None,
            "ok": sum(o.status == "ok" for o in mine),
            "cones_hit": sum(o.cones_hit or 0 for o in mine),
        }
    return {
        "cases": len(cases),
        "runs": len(outcomes),
        "joint_worse": joint_worse(by, cases) if compared else None,
        "pair_ok_joint_not": pair_ok_joint_not(by, cases) if compared else None,
        "not_ok": {c: [o.case for o in outcomes if o.controller == c and o.status != "ok"] for c in controllers},
        "per_controller": medians,
    }


def markdown(outcomes: list[Outcome], controllers: tuple[str, ...], n: int = 5, ok_only: bool = False) -> str:
    """The worst ``n`` cases per controller, by the largest error (of the runs that ended ``ok``)."""
    lines = ["| controller | case | status | largest error [m] | cones | finish [s] |", "|---|---|---|---|---|---|"]
    for c in controllers:
        mine = (o for o in outcomes if o.controller == c and (o.status == "ok" or not ok_only))
        for o in sorted(mine, key=_error, reverse=True)[:n]:
            cones = "-" if o.cones_hit is None else str(o.cones_hit)
            finish = f"{o.finish_s:.1f}" if math.isfinite(o.finish_s) else "-"
            lines.append(f"| {c} | {o.case} | {o.status} | {o.lateral_max_m:.3g} | {cones} | {finish} |")
    return "\n".join(lines)


def plot(cases: list[Case], outcomes: list[Outcome], controllers: tuple[str, ...], out_dir: Path) -> list[Path]:
    """One figure per manoeuvre: the largest error against friction, a panel per mass and wind;
    a cross marks a run that did not end ``ok``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    by = {(o.case, o.controller): o for o in outcomes}
    masses = sorted({c.mass_scale for c in cases})
    winds = sorted({c.wind_scale for c in cases})
    written = []
    for manoeuvre in dict.fromkeys(c.manoeuvre for c in cases):
        fig, axes = plt.subplots(len(masses), len(winds), figsize=(4.2 * len(winds), 3.3 * len(masses)),
                                 sharex=True, sharey=True, squeeze=False)  # fmt: skip
        for (i, m), (j, w) in itertools.product(enumerate(masses), enumerate(winds)):
            ax = axes[i][j]
            mine = sorted((c for c in cases if (c.manoeuvre, c.mass_scale, c.wind_scale) == (manoeuvre, m, w)),
                          key=lambda c: c.mu)  # fmt: skip
            for k, ctrl in enumerate(controllers):
                runs = [by[(c.name, ctrl)] for c in mine]
                mu = [c.mu for c in mine]
                err = [max(o.lateral_max_m, 1e-3) for o in runs]
                (line,) = ax.plot(mu, err, marker="o", ms=4, label=ctrl, color=f"C{k}")
                bad = [(x, e) for x, e, o in zip(mu, err, runs, strict=True) if o.status != "ok"]
                if bad:
                    ax.plot(*zip(*bad, strict=True), "x", ms=9, mew=2, color=line.get_color())
            ax.set_yscale("log")
            ax.set_title(f"mass x{m:g}, wind x{w:g}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if i == len(masses) - 1:
                ax.set_xlabel("road friction mu (untold)")
            if j == 0:
                ax.set_ylabel("largest cross-track error [m]")
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"{manoeuvre}: beyond the limit (x: the run did not end ok)", fontsize=10)
        fig.tight_layout()
        path = out_dir / f"limits_{MANOEUVRES[manoeuvre][0]}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--quick", action="store_true", help="nominal mass and wind, friction 1.0, 0.6, 0.4")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--markdown", action="store_true", help="print the worst five cases per controller")
    ap.add_argument("--plot", type=Path, metavar="DIR", help="write one figure per manoeuvre here")
    ap.add_argument("--outcomes", type=Path, metavar="FILE", help="write every run's outcome here (JSON)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an override for every run")
    args = ap.parse_args()
    controllers = tuple(args.controllers.split(","))
    cases = grid(args.quick)
    jobs = [(case, c, tuple(args.set)) for case in cases for c in controllers]
    with ProcessPoolExecutor(args.workers) as pool:
        outcomes = list(pool.map(run_one, jobs, chunksize=2))
    for o in outcomes:
        if o.status != "ok":
            print(f"{o.case}/{o.controller}: {o.status}: {o.message}", file=sys.stderr)
    if args.markdown:
        print(markdown(outcomes, controllers), file=sys.stderr)
        print("\nOf the runs that ended ok:\n\n" + markdown(outcomes, controllers, ok_only=True), file=sys.stderr)
    if args.plot:
        for path in plot(cases, outcomes, controllers, args.plot):
            print(f"wrote {path}", file=sys.stderr)
    if args.outcomes:
        args.outcomes.write_text(json.dumps([asdict(o) for o in outcomes], indent=1))
    print(json.dumps(summary(outcomes, controllers)))


if __name__ == "__main__":
    main()
