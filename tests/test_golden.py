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
    assert golden.moved(golden.measure(case), GOLDEN[name]) == []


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
