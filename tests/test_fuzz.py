"""Property-based tests of every loader: each input loads or raises an AvctlError naming its source.

50 generated cases each in the default run, 500 with ``-m slow``.
"""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avctl.campaign.spec import load_campaign
from avctl.config import dumps_toml, read_toml
from avctl.errors import AvctlError
from avctl.road.library import load_scenario
from avctl.road.path import Path as RoadPath
from avctl.settings.run import load_run_config
from avctl.vehicle.params import load_vehicle, preset_path

FAST = settings(max_examples=50, deadline=5000, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=500, deadline=5000, suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from([0.0, -1.0, 1e300, -1e-300, 2.0, 0.5]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=5), st.lists(st.floats(-100, 100), min_size=0, max_size=6))

VALID_SCENARIO = {
    "scenario": {"name": "fuzz", "duration_s": 5.0},
    "path": {"x_m": [0.0, 20.0, 40.0, 60.0], "y_m": [0.0, 0.0, 2.0, 2.0]},
    "speed": {"along": "s", "at": [0.0, 60.0], "speed_kph": [30.0, 40.0]},
    "wind": {"speed_kph": 10.0, "from_deg": 90.0},
    "road": {"mu": 0.9},
    "initial": {"lateral_offset_m": 0.0},
}
VALID_RUN = {"pid": {"kp": 1.0}, "mpc": {"horizon": 5}, "planner": {"preview_s": 0.5}, "vehicle": {"mass_kg": 1500.0}}
VALID_CAMPAIGN = {
    "campaign": {"name": "f", "scenario": "straight", "samples": 2, "seed": 1},
    "base": {"scenario.duration_s": 1.0},
    "random": {"scenario.mu": {"uniform": [0.5, 1.0]}},
}


@st.composite
def mutated(draw, base):
    """A nested dict derived from ``base`` by a few random deletions, insertions and replacements."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(sorted(doc)))
        if not isinstance(doc[table], dict) or draw(st.integers(0, 9)) == 0:
            doc[table] = draw(values)
            continue
        op = draw(st.sampled_from(["delete", "insert", "replace", "replace"]))
        keys = sorted(doc[table])
        if op == "delete" and keys:
            del doc[table][draw(st.sampled_from(keys))]
        elif op == "insert":
            doc[table][draw(st.text(alphabet="abcdefgh_.", min_size=1, max_size=8))] = draw(values)
        elif keys:
            doc[table][draw(st.sampled_from(keys))] = draw(values)
    return doc


def write(doc) -> Path:
    folder = Path(tempfile.mkdtemp())
    path = folder / "fuzzed.toml"
    try:
        path.write_text(dumps_toml(doc))
    except (TypeError, ValueError):
        path.write_text("[[[not toml")
    return path


def check(load, path: Path) -> None:
    try:
        load(path)
    except AvctlError as exc:
        assert path.name in str(exc) or "--set" in str(exc), str(exc)


def body_vehicle(data):
    base = read_toml(preset_path("paper_sedan"))
    check(load_vehicle, write(data.draw(mutated(base))))


def body_scenario(data):
    check(lambda p: load_scenario(str(p)), write(data.draw(mutated(VALID_SCENARIO))))


def body_run_config(data):
    check(lambda p: load_run_config(p, scenario_name="straight"), write(data.draw(mutated(VALID_RUN))))


def body_campaign(data):
    check(load_campaign, write(data.draw(mutated(VALID_CAMPAIGN))))


def body_overrides(data):
    key = data.draw(
        st.sampled_from(
            [
                "vehicle.mass_kg",
                "mpc.horizon",
                "pid.kp",
                "scenario.mu",
                "rls.enabled",
                "run.controller",
                "plant.step_s",
                "nope.key",
                "mpc",
                "a.b.c",
                "sim.x",
            ]
        )
    )
    raw = data.draw(st.one_of(st.text(max_size=10), st.floats(allow_nan=True).map(repr), st.integers().map(str)))
    try:
        load_run_config(overrides=[f"{key}={raw}"], scenario_name="straight")
    except AvctlError:
        pass


def body_points(data):
    n = data.draw(st.integers(0, 8))
    floats = st.floats(allow_nan=True, allow_infinity=True, min_value=None, max_value=None, width=64)
    x = data.draw(st.lists(floats, min_size=n, max_size=n))
    y = data.draw(st.lists(floats, min_size=data.draw(st.sampled_from([n, max(n - 1, 0)])), max_size=n))
    try:
        p = RoadPath(np.array(x), np.array(y))
    except AvctlError:
        return
    assert math.isfinite(p.length_m) and p.length_m > 0
    assert np.all(np.isfinite(p.curvature))


BODIES = [body_vehicle, body_scenario, body_run_config, body_campaign, body_overrides, body_points]


@pytest.mark.parametrize("body", BODIES, ids=lambda b: b.__name__)
def test_loaders_fast(body):
    FAST(given(st.data())(body))()


@pytest.mark.slow
@pytest.mark.parametrize("body", BODIES, ids=lambda b: b.__name__)
def test_loaders_500(body):
    SLOW(given(st.data())(body))()


def test_the_fuzz_tests_memory_cap_makes_a_runaway_allocation_an_error():
    import resource

    from tests.conftest import FUZZ_MEMORY_CAP_BYTES

    assert resource.getrlimit(resource.RLIMIT_DATA)[0] <= FUZZ_MEMORY_CAP_BYTES
    with pytest.raises(MemoryError):
        np.ones(FUZZ_MEMORY_CAP_BYTES // 8 + 1)
