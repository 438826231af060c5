"""`avctl tune`'s throughput: one tuning of the E-MPC's two weights (improved PSO, 3 generations
of 8 candidates and the defaults) on 8 perturbed runs of the paper's lane change (half held out
for the test, split by run), on 1 local worker and on 2, each from an empty cache, in this process;
each three times, alternating, and each worker count's least wall counts.

Last line: JSON {"evaluations" (runs of a tuning), "evals_per_s_1_worker", "evals_per_s_2_workers",
"speedup_2_workers", "same_history" (every tuning found the same, row for row), "best", "rounds"}.
Goal: speedup_2_workers >= 1.6.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

import pandas as pd

from avctl.tuning.tune_command import TIMING, TuneRequest, run_tuning

SPEC = """
[campaign]
name = "bench-tune"
scenario = "paper-lane-change"
controller = "e-mpc"
samples = 8
seed = 5
[random]
"scenario.mu" = { uniform = [0.5, 1.0] }
"vehicle.mass_kg" = { uniform = [1575.0, 2050.0] }
"scenario.wind_scale" = { uniform = [1.0, 2.0] }
"""


def request(spec: Path, workers: int, budget: int = 24) -> TuneRequest:
    return TuneRequest(str(spec), ["mpc.q_lateral=5:200:log", "mpc.r_steer_rate=0.1:10:log"],
                       ["lateral_max_abs_m@worst"], budget=budget, population=8, seed=3,
                       workers=workers)  # fmt: skip


def history(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "history.parquet")
    return df.drop(columns=[c for c in TIMING if c in df.columns])


def main(rounds: int = 3) -> None:
    """Each worker count tuned ``rounds`` times, alternating, each from an empty cache; its best
    round counts (this machine's timings jump between runs: the least wall is the one least
    disturbed)."""
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(SPEC)
        run_tuning(request(spec, 2, budget=16), Path(tmp) / "warm", progress=False)  # kernels, forkserver
        out: dict[str, object] = {}
        walls: dict[int, float] = {1: math.inf, 2: math.inf}
        for r in range(rounds):
            for workers in (1, 2):
                t0 = time.perf_counter()
                summary = run_tuning(request(spec, workers), Path(tmp) / f"w{workers}-{r}", progress=False)
                walls[workers] = min(walls[workers], time.perf_counter() - t0)
                out["evaluations"] = summary["runs"]
                out["best"] = summary["best"]
        for workers in (1, 2):
            runs_per_s = summary["runs"] / walls[workers]
            out[f"evals_per_s_{workers}_worker{'s' if workers > 1 else ''}"] = round(runs_per_s, 3)
        out["speedup_2_workers"] = round(walls[1] / walls[2], 3)
        out["same_history"] = all(
            history(Path(tmp) / "w1-0").equals(history(Path(tmp) / f"w{w}-{r}")) for w in (1, 2) for r in range(rounds)
        )
        out["rounds"] = rounds
        out["wall_1_worker_s"], out["wall_2_workers_s"] = round(walls[1], 2), round(walls[2], 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
