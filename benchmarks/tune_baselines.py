"""How the classical peers' defaults were chosen: one coarse grid each, tuned once, then fixed.

Objective: the mean over the paper's lane change and Falcone's double lane change (two manoeuvres,
neither of them a table row's ISO track) of log10(lateral MSE), plus 10 for a run that did not end
"ok". The E-MPC's and the PID's settings stay at their defaults. Last line: JSON with the best
setting of each law and its objective.
"""

from __future__ import annotations

import itertools
import json
import math

from avctl.sim.loop import run

TUNE_ON = (("paper-lane-change", []), ("falcone-dlc", ["scenario.speed_kph=54"]))
GRIDS = {
    "pure-pursuit": {
        "pure_pursuit_lookahead_time_s": [0.3, 0.45, 0.6, 0.8, 1.0],
        "pure_pursuit_lookahead_min_m": [0.5, 1.5, 3.0, 5.0, 8.0],
    },
    "stanley": {"stanley_gain": [0.5, 1.0, 1.5, 2.5, 4.0, 6.0, 10.0], "stanley_softening_mps": [1.0, 2.0, 5.0, 10.0]},
    "lqr": {
        "lqr_q_lateral": [1.0, 5.0, 20.0, 80.0],
        "lqr_q_heading": [0.5, 2.0, 8.0, 30.0, 100.0],
        "lqr_r": [0.1, 0.3, 1.0, 5.0, 20.0],
    },
}


def score(controller: str, setting: dict[str, float]) -> float:
    total = 0.0
    for scenario, extra in TUNE_ON:
        r = run(scenario, controller, overrides=extra + [f"baseline.{k}={v}" for k, v in setting.items()])
        mse = r.metrics["lateral_mse_m2"]
        total += (math.log10(mse) if mse > 0 else -12.0) + (0.0 if r.status == "ok" else 10.0)
    return total / len(TUNE_ON)


def main() -> None:
    best = {}
    for controller, grid in GRIDS.items():
        keys = list(grid)
        scored = [
            (score(controller, dict(zip(keys, values, strict=True))), dict(zip(keys, values, strict=True)))
            for values in itertools.product(*grid.values())
        ]
        s, setting = min(scored, key=lambda x: x[0])
        best[controller] = {"objective": s, **setting}
        print(controller, best[controller], flush=True)
    print(json.dumps(best))


if __name__ == "__main__":
    main()
