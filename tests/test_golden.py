"""End-to-end regression bands: every golden case within its band (see ``tests/golden.py``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests import golden

GOLDEN = golden.load()


def test_every_case_has_a_golden_record():
    assert set(GOLDEN) == set(golden.CASES)
    for name, case in golden.CASES.items():
        assert set(GOLDEN[name]) == {"status", *case.metrics}, name


@pytest.mark.parametrize("name", sorted(golden.CASES))
def test_within_band(name):
    case = golden.CASES[name]
    if case.needs_commonroad and not Path(case.scenario).exists():
        pytest.skip(f"no {case.scenario} beside this checkout")
    measured = golden.measure(case)
    assert golden.moved(measured, GOLDEN[name], case.rel_band) == []
    assert golden.beyond_paper(case, measured) == []


def test_the_robustness_worst_case_is_held():
    """The suite's worst settled error per controller is one of the cases above, so a 2x worse
    worst case leaves that case's band; here the worst itself is pinned against the bands."""
    for controller in ("e-mpc", "mpc"):
        worst = max(
            GOLDEN[n]["lateral_max_after_settle_m"]
            for n, c in golden.CASES.items()
            if c.robustness and c.controller == controller and math.isfinite(GOLDEN[n]["lateral_max_after_settle_m"])
        )
        assert golden.band("lateral_max_after_settle_m", worst) < worst  # 2x worse is outside the band


def test_the_bands_catch_a_doubling_and_hold_a_rounding():
    record = {"status": "ok", "lateral_mse_m2": 1.5e-5, "lateral_max_abs_m": 0.0087, "speed_mse_mps2": 0.0198}
    doubled = {k: (2 * v if k != "status" else v) for k, v in record.items()}
    assert len(golden.moved(doubled, record)) == 3
    rounded = {k: (v * (1 + 1e-9) if k != "status" else v) for k, v in record.items()}
    assert golden.moved(rounded, record) == []
    assert golden.moved({**record, "status": "off-path"}, record) == ["status ok -> off-path"]
    assert golden.moved({**record, "lateral_max_abs_m": math.nan}, record) != []


def test_a_headline_regression_of_15_percent_fails():
    paper_runs = {n for n, c in golden.CASES.items() if c.rel_band == golden.HEADLINE_BAND}
    assert paper_runs == {"lane change / e-mpc", "lane change / mpc", "lane change, paper PID / e-mpc",
                          "general / e-mpc", "general / mpc", "lane change / joint-mpc",
                          "general / joint-mpc"}  # fmt: skip
    for name in paper_runs:
        case = golden.CASES[name]
        worse = {k: (1.15 * v if k != "status" else v) for k, v in GOLDEN[name].items()}
        caught = golden.moved(worse, GOLDEN[name], case.rel_band)
        # Every figure but a count of 2 pedal reversals, whose band is +-2 (a count moves by one).
        assert len(caught) >= len(case.metrics) - (GOLDEN[name].get("pedal_reversals", 99) < 10), (name, caught)


def test_the_paper_bar_is_the_printed_figure():
    assert golden.printed_bound(0.0187) == pytest.approx(0.01875)
    assert golden.printed_bound(2.12e-4) == pytest.approx(2.125e-4)
    assert golden.printed_bound(0.053) == pytest.approx(0.0535)
    case = golden.CASES["general / e-mpc"]
    assert golden.beyond_paper(case, {**GOLDEN["general / e-mpc"], "speed_mse_mps2": 0.01876}) != []
    assert golden.beyond_paper(case, GOLDEN["general / e-mpc"]) == []


def test_the_readme_claims_are_the_ones_held():
    """Every row of the README's table against the paper is a figure ``beyond_paper`` holds, for both
    our MPCs, so a claim cannot be added to the README without a test behind it."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = readme.split("## Against the paper", 1)[1].split("\n\n")[2]
    names = {"lateral MSE": "lateral_mse_m2", "max lateral error": "lateral_max_abs_m",
             "heading MSE": "heading_mse_rad2", "speed MSE": "speed_mse_mps2"}  # fmt: skip
    rows = [line.split("|")[1:-1] for line in table.splitlines()[2:]]
    assert rows
    for run, metric, ours_e, ours_m, paper_e, *_ in rows:
        key = names[metric.strip().split(" [")[0]]
        for controller, ours in (("e-mpc", ours_e), ("mpc", ours_m)):
            case = golden.CASES[f"{run.strip()} / {controller}"]
            assert case.paper_bar is not None and case.paper_bar[key] == float(paper_e), (run, metric)
            assert key in case.metrics
            assert float(ours) <= golden.printed_bound(float(paper_e)), (run, metric, controller)


def test_a_short_preview_fails_the_suite():
    """The speed planner's preview at 0.2 s instead of 1.0 s (issue 30): the general run's figures
    leave their band, and its speed MSE is worse than the paper's."""
    case = golden.CASES["general / e-mpc"]
    short = golden.Case(case.scenario, case.controller, ("planner.preview_s=0.2",), case.metrics,
                        rel_band=case.rel_band, paper_bar=case.paper_bar)  # fmt: skip
    measured = golden.measure(short)
    assert golden.moved(measured, GOLDEN["general / e-mpc"], case.rel_band) != []
    assert golden.beyond_paper(short, measured) != []
