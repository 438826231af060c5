"""Golden metrics: the end-to-end figures the suite holds each change to, and the command that
updates them.

Each case is one closed-loop run; ``golden_metrics.json`` keeps what it measured when last updated
on purpose. ``tests/test_golden.py`` re-runs the cases and asserts every figure within ``band`` of
its golden value, on both sides: a regression fails, and so does an unexplained improvement (update
the file, and say why in the commit). The paper's own bounds are not here; they are compared in
``benchmarks/bench_closed_loop.py`` and the docs.

    python tests/golden.py            # measure, print what moved and by how much
    python tests/golden.py --update   # ... and write golden_metrics.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from avctl.road.library import PAPER_GENERAL, PAPER_LANE_CHANGE

GOLDEN_FILE = Path(__file__).with_name("golden_metrics.json")
COMMONROAD = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"
"""The development CommonRoad scenarios beside the checkout (CI has them; elsewhere those cases skip)."""

TRACKING = ("lateral_mse_m2", "lateral_max_abs_m", "heading_mse_rad2", "speed_mse_mps2")
COMFORT = ("pedal_reversals", "longitudinal_jerk_rms_mps3", "energy_wh")
SETTLED = ("lateral_max_after_settle_m",)

REL_BAND = 0.25
"""A figure may move by this share of its golden value either way (a 2x regression fails)."""
HEADLINE_BAND = 0.10
"""The paper runs' share: a 15 % regression of one of their headline figures fails."""
ABS_FLOOR = {
    "lateral_mse_m2": 1e-7,
    "lateral_max_abs_m": 2e-4,
    "lateral_max_after_settle_m": 2e-4,
    "heading_mse_rad2": 1e-7,
    "speed_mse_mps2": 1e-4,
    "pedal_reversals": 2.0,
    "longitudinal_jerk_rms_mps3": 0.05,
    "energy_wh": 0.5,
}
"""...or by this much, where that is more: figures near zero move by rounding alone."""


@dataclass(frozen=True)
class Case:
    scenario: str
    controller: str
    overrides: tuple[str, ...] = ()
    metrics: tuple[str, ...] = TRACKING + COMFORT
    robustness: bool = False
    """A case of the robustness suite (``benchmarks/bench_robustness.py``): its settled error counts
    toward the suite's worst case."""
    rel_band: float = REL_BAND
    paper_bar: dict[str, float] | None = None
    """The paper's figures the README claims this case matches or beats (``beyond_paper``)."""

    @property
    def needs_commonroad(self) -> bool:
        return self.scenario.endswith(".xml")


def _robust(label: str, scenario: str, *overrides: str) -> dict[str, Case]:
    """A robustness case for both MPCs: the largest error, and the largest after settling."""
    metrics = ("lateral_max_abs_m", *SETTLED)
    return {f"robust: {label} / {c}": Case(scenario, c, overrides, metrics, robustness=True) for c in ("e-mpc", "mpc")}


NO_TRAFFIC = ("follow.enabled=false", "sim.judge_collisions=false", "sim.end_at_goal=false", "run.planner=lane",
              "commonroad.keep_declared_limits=false")  # fmt: skip
"""The map's route tracked as it is, at the nominal car's limits: the controller's test, not the
planner's nor the solution's."""
OFFSET = ("scenario.lateral_offset_m=1.0",)
LANE_BAR, GENERAL_BAR = PAPER_LANE_CHANGE["e-mpc"], PAPER_GENERAL["e-mpc"]
"""The README holds both our MPCs to the paper's better controller, its E-MPC."""
HEAD = {"rel_band": HEADLINE_BAND}
CASES: dict[str, Case] = {
    "lane change / e-mpc": Case("paper-lane-change", "e-mpc", paper_bar=LANE_BAR, **HEAD),
    "lane change / mpc": Case("paper-lane-change", "mpc", paper_bar=LANE_BAR, **HEAD),
    "lane change, paper PID / e-mpc": Case("paper-lane-change", "e-mpc", ("pid.mode=paper",), **HEAD),
    "general / e-mpc": Case("paper-general", "e-mpc", paper_bar=GENERAL_BAR, **HEAD),
    "general / mpc": Case("paper-general", "mpc", metrics=TRACKING, paper_bar=GENERAL_BAR, **HEAD),
    "lane change / joint-mpc": Case("paper-lane-change", "joint-mpc", paper_bar=LANE_BAR, **HEAD),
    "general / joint-mpc": Case("paper-general", "joint-mpc", paper_bar=GENERAL_BAR, **HEAD),
    **{
        f"lane change on {plant} / {c}": Case("paper-lane-change", c, (f"run.plant={plant}",), TRACKING)
        for plant in ("commonroad-mb", "commonroad-std")
        for c in ("e-mpc", "mpc")
    },
    **_robust("lane change, mu 0.5", "paper-lane-change", "scenario.mu=0.5"),
    **_robust("general, mu 0.6", "paper-general", "scenario.mu=0.6"),
    **_robust("lane change, mass +30%", "paper-lane-change", "vehicle.mass_kg=2047.5"),
    **_robust("junction turn 6 m", "junction-turn", "scenario.radius_m=6"),
    **_robust("S-bend 10 m", "s-bend", "scenario.radius_m=10"),
    **_robust("1 m offset at 1 m/s", "straight", *OFFSET, "scenario.speed_kph=3.6", "scenario.duration_s=20"),
    **_robust("1 m offset at 15 m/s", "straight", *OFFSET, "scenario.speed_kph=54", "scenario.duration_s=12"),
    **_robust("lane change, sensor noise", "paper-lane-change", "plant.noise=true"),
    **_robust("USA_Peach", str(COMMONROAD / "USA_Peach-4_8_T-1.xml"), *NO_TRAFFIC),
    **_robust("DEU_Flensburg", str(COMMONROAD / "DEU_Flensburg-10_1_T-1.xml"), *NO_TRAFFIC),
}


def measure(case: Case) -> dict[str, float]:
    """The case's figures, and its status."""
    from avctl.sim.loop import run

    r = run(case.scenario, case.controller, None, list(case.overrides), 0)
    return {"status": r.status, **{k: float(r.metrics[k]) for k in case.metrics}}


def band(metric: str, golden: float, rel: float = REL_BAND) -> float:
    """How far ``metric`` may move from its golden value."""
    return max(rel * abs(golden), ABS_FLOOR[metric])


def printed_bound(value: float) -> float:
    """The largest figure that still prints as the paper's ``value``: half a unit of its last
    printed digit above it (0.0187 -> 0.01875), so that "matches the paper" means what it says."""
    return value + 0.5 * 10.0 ** Decimal(repr(value)).as_tuple().exponent


def beyond_paper(case: Case, measured: dict[str, float]) -> list[str]:
    """The figures the README claims match or beat the paper's, where they no longer do."""
    bar = case.paper_bar or {}
    return [f"{k}: {measured[k]:.4g} worse than the paper's {bar[k]:.4g}"
            for k in case.metrics if k in bar and not measured[k] <= printed_bound(bar[k])]  # fmt: skip


def moved(measured: dict[str, float], golden: dict[str, float], rel: float = REL_BAND) -> list[str]:
    """What left its band (``rel`` of the golden value): one line per figure (empty when all hold)."""
    out = []
    if measured["status"] != golden["status"]:
        out.append(f"status {golden['status']} -> {measured['status']}")
    for k, g in golden.items():
        if k == "status":
            continue
        m = measured[k]
        if not (math.isfinite(m) and abs(m - g) <= band(k, g, rel)):
            change = f"{m / g:.2f}x" if g else f"{m - g:+.3g}"
            out.append(f"{k}: {g:.4g} -> {m:.4g} ({change}; band +-{band(k, g, rel):.3g})")
    return out


def load() -> dict[str, dict[str, float]]:
    return json.loads(GOLDEN_FILE.read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description="measure the golden cases; --update writes them")
    ap.add_argument("--update", action="store_true", help="write golden_metrics.json")
    args = ap.parse_args()
    old = load() if GOLDEN_FILE.exists() else {}
    new: dict[str, dict[str, float]] = {}
    for name, case in CASES.items():
        if case.needs_commonroad and not Path(case.scenario).exists():
            print(f"{name}: skipped (no {case.scenario})", file=sys.stderr)
            if name in old:
                new[name] = old[name]
            continue
        new[name] = measure(case)
        if name not in old:
            print(f"{name}: new {new[name]}")
            continue
        for k, g in old[name].items():
            m = new[name].get(k)
            if k == "status" or m is None:
                if m != g:
                    print(f"{name}: {k} {g} -> {m}")
                continue
            flag = "  OUT OF BAND" if abs(m - g) > band(k, g, case.rel_band) else ""
            if m != g:
                print(f"{name}: {k} {g:.6g} -> {m:.6g} ({(m - g) / g * 100 if g else math.inf:+.2f} %){flag}")
    if args.update:
        GOLDEN_FILE.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
