"""This checkout against an earlier release: the MPC step and both paper runs' loop, side by side.

The machines are shared and noisy, so the two trees are timed in alternation, each round in a fresh
process per tree (one package of one name per process), on the same machine, and the ratios of
the best rounds are reported: the least of the rounds' median MPC steps and the highest of their
real-time factors. A process's timings here are bimodal (the same tree's median step is 35 us in
one process and 57 us in the next, whichever tree it is), so a median over a few rounds is
decided by how many of each tree's rounds drew the slow mode; the best round is the undisturbed
one (as ``timeit`` advises). ``--ref`` is any git revision (default ``HEAD``: the
working tree against its last commit); it is checked out in a temporary worktree and removed after.

    python benchmarks/bench_vs_release.py --ref 77d7f1e --rounds 5

Last line: JSON {"ref", "rounds", "mpc_step_median_us", "ref_mpc_step_median_us",
"mpc_step_ratio", "lane_change_rtf", "ref_lane_change_rtf", "lane_change_rtf_ratio",
"general_rtf", "ref_general_rtf", "general_rtf_ratio", ...}. A step ratio above 1 or an rtf ratio
below 1 is this checkout slower. Goal: neither worse than 1.10 (10 %, beyond the noise of rounds).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, time
import numpy as np
from avctl.control.lpv_model import BicycleParams
from avctl.control.mpc import LateralMPC, MPCSettings
from avctl.sim.loop import run

settings = MPCSettings(cost="enhanced", steering_lag_s=0.05)
mpc = LateralMPC(BicycleParams(1575.0, 2875.0, 1.2, 1.6), settings)
rng = np.random.default_rng(0)
def sample():
    return (rng.normal(0, [0.2, 0.02, 0.05, 0.2, 0.03]), float(rng.uniform(-0.05, 0.05)),
            float(rng.uniform(5, 30)), float(rng.uniform(4e4, 1.1e5)), float(rng.uniform(4e4, 1.1e5)),
            rng.normal(0, 0.05, settings.horizon))
for _ in range(50):
    mpc.step(*sample())
times = []
for _ in range(STEPS):
    case = sample()
    t0 = time.perf_counter()
    mpc.step(*case)
    times.append(time.perf_counter() - t0)
out = {"mpc_step_median_us": float(np.median(times) * 1e6)}
for key, scenario in (("lane_change", "paper-lane-change"), ("general", "paper-general")):
    run(scenario, "e-mpc")  # warm-up: compiled kernels and caches
    t0 = time.perf_counter()
    r = run(scenario, "e-mpc")
    out[key + "_rtf"] = r.metrics["sim_time_s"] / (time.perf_counter() - t0)
    out[key + "_lateral_mse_m2"] = float(r.metrics["lateral_mse_m2"])
print(json.dumps(out))
"""


def probe(src: Path, steps: int, cache: Path) -> dict[str, float]:
    """One round on the tree whose sources are ``src``, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(src), "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE.replace("STEPS", str(steps))], env=env, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"bench_vs_release: the probe failed on {src}: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD", help="the git revision to compare against (default HEAD)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3000, help="MPC steps timed per round")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="avctl-ref-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), args.ref], check=True)
        try:
            trees = {"ref": tree / "src", "here": ROOT / "src"}
            rows: dict[str, list[dict[str, float]]] = {"ref": [], "here": []}
            for name in trees:  # warm each tree's numba cache once, untimed
                probe(trees[name], 100, Path(tmp) / f"cache-{name}")
            for k in range(args.rounds):
                order = ("ref", "here") if k % 2 == 0 else ("here", "ref")  # neither always goes first
                for name in order:
                    rows[name].append(probe(trees[name], args.steps, Path(tmp) / f"cache-{name}"))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    best = {"mpc_step_median_us": min, "lane_change_rtf": max, "general_rtf": max}
    med = {name: {key: best.get(key, statistics.median)([r[key] for r in rows[name]]) for key in rows[name][0]}
           for name in rows}  # fmt: skip
    out: dict[str, object] = {"ref": args.ref, "rounds": args.rounds}
    ratios = {"mpc_step_median_us": "mpc_step_ratio", "lane_change_rtf": "lane_change_rtf_ratio",
              "general_rtf": "general_rtf_ratio"}  # fmt: skip
    for key, ratio in ratios.items():
        out[key], out["ref_" + key] = med["here"][key], med["ref"][key]
        out[ratio] = med["here"][key] / med["ref"][key]
    for key in ("lane_change_lateral_mse_m2", "general_lateral_mse_m2"):  # same physics, or why not
        out[key], out["ref_" + key] = med["here"][key], med["ref"][key]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
