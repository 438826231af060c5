"""A folder of CommonRoad files end to end: the batch command against one process per file, in one run.

Usage: ``python benchmarks/bench_batch.py [FOLDER] [--workers 2] [--traffic recorded|sumo]`` (default
folder ``../shared/data/commonroad/``). Three passes over the same files, each as a user runs them:

* **one by one**: ``avctl run FILE --no-figures``, a process per file, one after another (what
  running a benchmark set meant before the batch command);
* **batch, cold**: ``avctl run FOLDER --no-figures --workers N`` with an empty kernel cache
  (``NUMBA_CACHE_DIR`` fresh: every kernel compiles once);
* **batch, warm**: the same again (``--force``), the kernels cached.

Each pass writes into its own directory; the results (valid, goals, collisions) and the traces (their
hash, the timing columns left out) must be equal in all three, else ``results_equal`` is false and the
differing files are listed. The JSON's times are the warm batch's: ``total_wall_s`` (the command's
wall time), ``sum_loop_wall_s`` (the closed loops' own time, summed over the files' planning problems),
``sum_verdict_s`` (CommonRoad's verdicts), ``overhead_ratio`` (the files' summed wall time in their
workers over their loops'), ``overhead_ratio_without_verdict`` (the same without the verdicts),
``median_file_wall_s`` and ``median_file_wall_without_verdict_s``, ``files_per_hour`` (at the warm
batch's pace); ``warm_over_one_by_one`` is the ratio of the wall times. ``schedule_bound_wall_s`` is
the least any schedule of the warm files on the workers could take (the longest file's wall time, or
the files' sum shared out evenly, whichever is more): a batch bounded by one long file (the longest,
``longest_file``) cannot go below it; ``warm_rest_over_one_by_one_rest`` is the ratio for the other
files (their summed warm wall time over the workers, against their one-by-one time). Last line: JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"


def avctl(*args: str, env: dict[str, str] | None = None) -> float:
    """Run the console script; its wall time [s]."""
    t0 = time.perf_counter()
    done = subprocess.run(["avctl", *args], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        sys.exit(f"avctl {' '.join(args)} exited {done.returncode}: {done.stderr[-1000:]}")
    return time.perf_counter() - t0


def outcomes(root: Path) -> dict[str, tuple]:
    """Each run directory's (status, solution_valid, goal_reached, trace hash without timings)."""
    out = {}
    for trace in sorted(root.rglob("trace.parquet")):
        df = pd.read_parquet(trace)
        df = df[[c for c in df.columns if not c.endswith("_us")]]
        digest = hashlib.sha256(pd.util.hash_pandas_object(df, index=True).values.tobytes()).hexdigest()[:16]
        m = json.loads((trace.parent / "metrics.json").read_text())
        out[str(trace.parent.relative_to(root))] = (m["status"], m.get("goal_reached"), digest)
    for summary in root.rglob("metrics.json"):  # a file's verdict (a summary where it has several problems)
        m = json.loads(summary.read_text())
        key = str(summary.parent.relative_to(root)) + ":verdict"
        if "solution_valid" in m and (summary.parent / "solution.xml").is_file():
            out[key] = (m["solution_valid"], m.get("solution_cost"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default=str(DEFAULT_FOLDER))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--traffic", choices=("recorded", "sumo"), default="recorded")
    args = ap.parse_args()
    files = sorted(p for p in Path(args.folder).iterdir() if p.suffix in (".xml", ".pb"))
    traffic = ["--traffic", args.traffic]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        each = {f.stem: avctl("run", str(f), "--no-figures", "--out", str(root / "one" / f.stem), *traffic)
                for f in files}  # fmt: skip
        one_by_one = sum(each.values())
        cold_env = {**os.environ, "NUMBA_CACHE_DIR": str(root / "numba-cache")}
        batch = ["run", args.folder, "--no-figures", "--workers", str(args.workers), *traffic, "--force"]
        cold = avctl(*batch, "--out", str(root / "cold"), env=cold_env)
        warm = avctl(*batch, "--out", str(root / "warm"))
        summary = json.loads((root / "warm" / "summary.json").read_text())
        reference = outcomes(root / "one")
        differing = sorted(
            k for name in ("cold", "warm") for k, v in outcomes(root / name).items() if reference.get(k) != v
        ) + sorted(set(reference) ^ set(outcomes(root / "warm")))
    rows = summary["files"]
    walls = np.array([r["wall_s"] for r in rows])
    verdicts = np.array([r["verdict_s"] or 0.0 for r in rows])
    loops = sum(r["loop_wall_s"] for r in rows)
    print(f"one by one {one_by_one:.1f} s, batch cold {cold:.1f} s, warm {warm:.1f} s ({len(files)} files)")
    for r in rows:
        print(f"  {r['directory'][:34]:34s} {r['wall_s']:6.2f} s (loop {r['loop_wall_s']:.2f}, verdict "
              f"{r['verdict_s'] or 0:.2f}) valid={r['solution_valid']}")  # fmt: skip
    total = summary["total"]
    longest = max(rows, key=lambda r: r["wall_s"])
    # No schedule of these files on these workers ends sooner than the longest file, or than the
    # files' summed wall time shared out evenly.
    bound = max(longest["wall_s"], float(walls.sum()) / args.workers)
    rest = one_by_one - each[Path(longest["file"]).stem]
    print(json.dumps({
        "files": len(files), "workers": args.workers, "traffic": args.traffic,
        "total_wall_s": round(warm, 2), "cold_wall_s": round(cold, 2), "one_by_one_wall_s": round(one_by_one, 2),
        "warm_over_one_by_one": round(warm / one_by_one, 3), "cold_over_one_by_one": round(cold / one_by_one, 3),
        "sum_loop_wall_s": round(loops, 2), "sum_verdict_s": round(float(verdicts.sum()), 2),
        "overhead_ratio": round(float(walls.sum()) / loops, 2),
        "overhead_ratio_without_verdict": round(float((walls - verdicts).sum()) / loops, 2),
        "median_file_wall_s": round(float(np.median(walls)), 2),
        "median_file_wall_without_verdict_s": round(float(np.median(walls - verdicts)), 2),
        "files_per_hour": round(3600.0 * len(files) / warm),
        "longest_file": longest["directory"], "longest_file_wall_s": round(longest["wall_s"], 2),
        "schedule_bound_wall_s": round(bound, 2), "bound_over_one_by_one": round(bound / one_by_one, 3),
        "one_by_one_without_longest_s": round(rest, 2),
        "warm_rest_over_one_by_one_rest": round(float(walls.sum() - longest["wall_s"]) / args.workers / rest, 3),
        "solutions_valid": total["solutions_valid"], "goals_reached": total["goals_reached"],
        "collisions": total["collisions"], "results_equal": not differing, "differing": differing[:10],
    }))  # fmt: skip


if __name__ == "__main__":
    main()
