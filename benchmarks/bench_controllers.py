"""The controllers' table: e-mpc, mpc, lqr, stanley, pure-pursuit over five manoeuvres.

The paper's two runs, iso3888-1 at 80 km/h, iso3888-2 at 70 km/h and falcone-dlc at 15 m/s, each
with the speed planner on (it slows the ISO runs where their gate-centre paths are too tight for the
nominal speed). Prints a Markdown table (--markdown) and, as its last line, JSON with one object per
scenario and controller. ``--plant commonroad-mb`` or ``commonroad-std`` runs it on CommonRoad's models.
"""

from __future__ import annotations

import argparse
import json

from avctl.sim.loop import run

SCENARIOS = {
    "paper-lane-change": [],
    "paper-general": [],
    "iso3888-1": ["scenario.speed_kph=80"],
    "iso3888-2": ["scenario.speed_kph=70"],
    "falcone-dlc": ["scenario.speed_kph=54"],
}
CONTROLLERS = ("e-mpc", "mpc", "lqr", "stanley", "pure-pursuit")
COLUMNS = (
    ("status", "status"),
    ("lateral_mse_m2", "lat. MSE [m^2]"),
    ("lateral_max_abs_m", "lat. max [m]"),
    ("heading_mse_rad2", "heading MSE [rad^2]"),
    ("max_sideslip_deg", "max slip [deg]"),
    ("max_lateral_jerk_mps3", "max lat. jerk [m/s^3]"),
    ("steer_rate_max_rad_s", "max steer rate [rad/s]"),
    ("cones_hit", "cones hit"),
    ("controller_step_mean_us", "mean step [us]"),
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--plant", default="avctl", help="avctl, commonroad-mb or commonroad-std")
    args = parser.parse_args()
    run("paper-lane-change", "e-mpc")  # warm-up
    rows = []
    for scenario, extra in SCENARIOS.items():
        for controller in CONTROLLERS:
            m = run(scenario, controller, overrides=[*extra, f"run.plant={args.plant}"]).metrics
            rows.append(
                {
                    "scenario": scenario,
                    "controller": controller,
                    "plant": args.plant,
                    **{k: m.get(k) for k, _ in COLUMNS},
                }
            )
    if args.markdown:
        from avctl.report.tables import fmt

        print("| scenario | controller | " + " | ".join(label for _, label in COLUMNS) + " |")
        print("|---|---|" + "---|" * len(COLUMNS))
        for r in rows:
            print(f"| {r['scenario']} | {r['controller']} | " + " | ".join(fmt(r[k]) for k, _ in COLUMNS) + " |")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
