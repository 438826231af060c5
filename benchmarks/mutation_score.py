"""Mutation score of the controller's core modules, with cosmic-ray (slow: not in CI).

For each file, cosmic-ray lists every mutant (an operator swapped, a comparison flipped, a
constant changed, ...); mutants inside function annotations are left out (never evaluated, so
equivalent by construction); a random sample of ``--sample`` of the rest is run against the file's
own tests plus the golden end-to-end cases that exercise it, and a mutant is killed when a test
fails (or times out). The share killed is reported with its binomial standard error.

The mutants run on a copy of ``src/`` and ``tests/`` (cosmic-ray edits the file on disk), with a
numba cache of their own: numba compiles each mutated kernel afresh, so the njit-compiled paths
are mutated too, at the cost of a compile per mutant.

Usage: ``pip install cosmic-ray; python benchmarks/mutation_score.py [--sample 30] [--seed 0]
[--files mpc,pid]``. Last line: JSON ``{"files": {name: {"killed", "run", "score", "stderr",
"survivors"}}, ...}``.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import random
import shlex
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LANE_CHANGE = ("lane change / e-mpc", "lane change / mpc", "lane change, paper PID / e-mpc")
TARGETS = {
    "mpc": ("control/mpc.py", ["tests/control/test_mpc.py"], LANE_CHANGE),
    "estimation": (
        "control/estimation.py",
        ["tests/control/test_estimation.py"],
        (*LANE_CHANGE, "robust: lane change, mu 0.5 / e-mpc"),
    ),
    "pid": ("control/pid.py", ["tests/control/test_pid.py"], LANE_CHANGE),
    "speed_planner": (
        "control/speed_planner.py",
        ["tests/control/test_speed_planner.py"],
        ("general / e-mpc", "robust: junction turn 6 m / e-mpc", "robust: S-bend 10 m / e-mpc"),
    ),
    "stability": (
        "control/stability.py",
        ["tests/control/test_mpc.py", "tests/control/test_speed_planner.py"],
        ("lane change / e-mpc", "robust: junction turn 6 m / e-mpc"),
    ),
}
"""Each file, its own tests, and the golden end-to-end cases that exercise it."""


def copy_tree(work: Path) -> None:
    for part in ("src", "tests"):
        shutil.copytree(ROOT / part, work / part, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    shutil.copy(ROOT / "pyproject.toml", work / "pyproject.toml")


def test_command(tests: list[str], golden: tuple[str, ...]) -> str:
    """The pytest command a mutant must pass to survive (cosmic-ray splits it with shlex)."""
    cases = [f"tests/test_golden.py::test_within_band[{name}]" for name in golden]
    return shlex.join([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                       *tests, *cases])  # fmt: skip


def annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Where the file's function annotations are, as ((line, col), (end line, end col)): with
    ``from __future__ import annotations`` nothing evaluates them, so a mutant there is equivalent
    by construction. (Dataclass field annotations are kept: the configuration loader resolves
    them with ``typing.get_type_hints``.)"""
    spans = []
    for node in ast.walk(ast.parse(source)):
        notes = []
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns is not None:
            notes.append(node.returns)
        if isinstance(node, ast.arg) and node.annotation is not None:
            notes.append(node.annotation)
        spans += [((a.lineno, a.col_offset), (a.end_lineno or a.lineno, a.end_col_offset or 0)) for a in notes]
    return spans


def sample_work(session: Path, source: str, n: int, rng: random.Random) -> tuple[int, int]:
    """Keep a random sample of ``n`` of the session's work items, none in an annotation; returns
    how many there were, and how many of those were annotation mutants (left out)."""
    con = sqlite3.connect(session)
    spans = annotation_spans(source)
    rows = con.execute("SELECT job_id, start_pos_row, start_pos_col FROM mutation_specs").fetchall()
    in_note = {j for j, r, c in rows if any(a <= (r, c) < b for a, b in spans)}
    ids = [r[0] for r in con.execute("SELECT job_id FROM work_items") if r[0] not in in_note]
    keep = set(rng.sample(ids, min(n, len(ids))))
    drop = [(i,) for i in [*ids, *in_note] if i not in keep]
    con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", drop)
    con.executemany("DELETE FROM work_items WHERE job_id = ?", drop)
    con.commit()
    con.close()
    return len(ids) + len(in_note), len(in_note)


def score(session: Path) -> tuple[int, int, list[str]]:
    """Killed, run, and the surviving mutants (operator at line)."""
    con = sqlite3.connect(session)
    rows = con.execute(
        "SELECT r.test_outcome, m.operator_name, m.start_pos_row FROM work_results r "
        "JOIN mutation_specs m ON m.job_id = r.job_id WHERE r.worker_outcome = 'NORMAL'"
    ).fetchall()
    con.close()
    killed = sum(1 for outcome, _, _ in rows if outcome == "KILLED")
    survivors = [f"{op.split('/')[-1]} at line {line}" for outcome, op, line in rows if outcome == "SURVIVED"]
    return killed, len(rows), sorted(survivors)


def run_file(name: str, work: Path, n: int, rng: random.Random, timeout_s: float) -> dict:
    rel, tests, golden = TARGETS[name]
    cfg = work / f"{name}.toml"
    cfg.write_text(
        "[cosmic-ray]\n"
        f'module-path = "src/avctl/{rel}"\n'
        f"timeout = {timeout_s}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(test_command(tests, golden))}\n"
        '[cosmic-ray.distributor]\nname = "local"\n'
    )
    session = work / f"{name}.sqlite"
    env = {**os.environ, "PYTHONPATH": str(work / "src"), "NUMBA_CACHE_DIR": str(work / "numba-cache")}
    cr = shutil.which("cosmic-ray") or str(Path(sys.executable).with_name("cosmic-ray"))
    baseline = subprocess.run(shlex.split(test_command(tests, golden)), cwd=work, env=env, capture_output=True)
    if baseline.returncode != 0:  # else every mutant would count as killed
        raise SystemExit(f"{name}: the tests fail without a mutant:\n{baseline.stdout.decode()[-2000:]}")
    subprocess.run([cr, "init", str(cfg), str(session)], cwd=work, env=env, check=True, capture_output=True)
    total, annotations = sample_work(session, (work / "src" / "avctl" / rel).read_text(), n, rng)
    subprocess.run([cr, "exec", str(cfg), str(session)], cwd=work, env=env, check=True, capture_output=True)
    killed, ran, survivors = score(session)
    share = killed / ran if ran else math.nan
    return {
        "mutants": total,
        "annotation_mutants_left_out": annotations,
        "run": ran,
        "killed": killed,
        "score": share,
        "stderr": math.sqrt(share * (1 - share) / ran) if ran else math.nan,
        "survivors": survivors,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sample", type=int, default=30, help="mutants run per file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--files", default=",".join(TARGETS))
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant before it counts as killed")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    results = {}
    with tempfile.TemporaryDirectory(prefix="avctl-mutants-") as tmp:
        work = Path(tmp)
        copy_tree(work)
        for name in args.files.split(","):
            results[name] = run_file(name, work, args.sample, rng, args.timeout)
            r = results[name]
            print(f"{name}: {r['killed']}/{r['run']} killed ({r['score']:.0%} +- {r['stderr']:.0%}) of {r['mutants']}")
            for s in r["survivors"]:
                print(f"  survived: {s}")
    print(json.dumps({"sample_per_file": args.sample, "seed": args.seed, "files": results}))


if __name__ == "__main__":
    main()
