"""``benchmarks/bench_limits.py``: its grid and its two verdicts on the joint MPC against the pair."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "bench_limits", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_limits.py"
)
bench = sys.modules["bench_limits"] = importlib.util.module_from_spec(_spec)  # type: ignore[arg-type]
_spec.loader.exec_module(bench)  # type: ignore[union-attr]


def outcome(case: str, controller: str, error: float, status: str = "ok"):  # type: ignore[no-untyped-def]
    return bench.Outcome(case, controller, status, "", error, None, 10.0 if status == "ok" else math.nan)


def test_the_grid_has_every_manoeuvre_friction_mass_and_wind():
    grid = bench.grid()
    assert len(grid) == 6 * 5 * 2 * 2 >= 40
    assert len({c.name for c in grid}) == len(grid)
    iso = next(c for c in grid if c.manoeuvre == "ISO 3888-1" and c.wind_scale == 2.0 and c.mass_scale == 1.3)
    overrides = iso.overrides(1575.0)
    assert "scenario.crosswind_kph=36" in overrides and "scenario.wind_scale=2" in overrides
    assert "vehicle.mass_kg=2047.5" in overrides
    paper = next(c for c in grid if c.manoeuvre == "general")
    assert not any("crosswind" in o for o in paper.overrides(1575.0))  # the paper's own wind


@pytest.mark.parametrize(
    ("pair", "joint", "worse"),
    [
        ((0.10, 0.20), 0.109, False),  # within 1.1x of the better pair controller
        ((0.10, 0.20), 0.111, True),
        ((0.01, 0.02), 0.049, False),  # over 1.1x, but within 5 cm
        ((0.01, 0.02), 0.051, True),
        ((0.30, math.nan), 0.31, False),  # a crashed pair run counts as the worst
    ],
)
def test_joint_worse_is_over_both_1_1x_the_better_pair_and_5_cm(pair, joint, worse):
    runs = [outcome("c", "e-mpc", pair[0]), outcome("c", "mpc", pair[1]), outcome("c", "joint-mpc", joint)]
    assert bench.summary(runs)["joint_worse"] == (["c"] if worse else [])


def test_pair_ok_joint_not_counts_only_where_a_pair_controller_ended_ok():
    off, lost = "off-path", "lost-control"
    runs = [
        outcome("a", "e-mpc", 0.5), outcome("a", "mpc", 0.6, off), outcome("a", "joint-mpc", 0.4, lost),
        outcome("b", "e-mpc", 5, off), outcome("b", "mpc", 5, off), outcome("b", "joint-mpc", 5, off),
    ]  # fmt: skip
    s = bench.summary(runs)
    assert s["pair_ok_joint_not"] == ["a"]
    assert s["cases"] == 2 and s["per_controller"]["joint-mpc"]["ok"] == 0
