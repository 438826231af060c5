"""Both paper runs end to end (E-MPC, default settings), after one warm-up run each.

Last line: JSON {"lane_change_real_time_factor", "general_real_time_factor", "lane_change_wall_s",
"general_wall_s", ...}. Goal: >= 100 on both on a 2-core machine.
"""

from __future__ import annotations

import json
import time

from avctl.sim.loop import run


def timed(scenario: str) -> tuple[float, float, dict]:
    run(scenario, "e-mpc")  # warm-up: compiled kernels and caches
    t0 = time.perf_counter()
    result = run(scenario, "e-mpc")
    wall = time.perf_counter() - t0
    return result.metrics["sim_time_s"] / wall, wall, result.metrics


def main() -> None:
    lc_rtf, lc_wall, lc = timed("paper-lane-change")
    g_rtf, g_wall, g = timed("paper-general")
    print(
        json.dumps(
            {
                "lane_change_real_time_factor": lc_rtf,
                "general_real_time_factor": g_rtf,
                "lane_change_wall_s": lc_wall,
                "general_wall_s": g_wall,
                "lane_change_sim_time_s": lc["sim_time_s"],
                "general_sim_time_s": g["sim_time_s"],
                "lane_change_status": lc["status"],
                "general_status": g["status"],
            }
        )
    )


if __name__ == "__main__":
    main()
