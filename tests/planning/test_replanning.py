"""The loop's re-planning with a planner of the user's own (``--planner FILE.py:CLASS``): a plan
that is driven, a planner that raises or overruns its budget (the run goes on with the last valid
plan, then brakes, and says so)."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.sim.loop import run

PLUGIN = """
import dataclasses, time
import numpy as np
from avctl.planning.lane import route_plan

MODE = {mode!r}

class Steady:
    name = "steady"

    def __init__(self, setup):
        self.scenario = setup.scenario
        self.calls = 0

    def reset(self):
        self.calls = 0

    def plan(self, obs):
        self.calls += 1
        if self.calls > 1 and MODE == "raise":
            raise RuntimeError("boom")
        if self.calls > 1 and MODE == "sleep":
            time.sleep(2.0)
        p = route_plan(self.scenario, obs, 5.0, 0.1)
        s = p.path.project(obs.meas.x_m, obs.meas.y_m).s_m + 8.0 * (p.t_s - obs.t_s)
        x, y = p.path.position(s)
        return dataclasses.replace(p, x_m=np.asarray(x), y_m=np.asarray(y), psi_rad=p.path.heading_at(s),
                                   v_mps=np.full(p.t_s.size, 8.0), timed=True, kind="8 m/s")
"""
ON = ["scenario.speed_kph=28.8", "scenario.duration_s=9"]


def _plugin(tmp_path, mode):
    f = tmp_path / f"steady_{mode}.py"
    f.write_text(PLUGIN.format(mode=mode))
    return f"{f}:Steady"


def test_a_plan_of_the_user_s_own_is_driven(tmp_path):
    r = run("straight", "e-mpc", None, [*ON, f"run.planner={_plugin(tmp_path, 'ok')}"])
    m = r.metrics
    assert r.status == "ok" and m["planner"] == "steady" and m["plan_failures"] == 0
    assert m["plans"] == int(np.ceil(9.0 / 0.3)) or m["plans"] == int(np.ceil(9.0 / 0.3)) + 1
    late = r.trace[r.trace.t_s > 3.0]
    assert late.vx_mps.mean() == pytest.approx(8.0, abs=0.1)  # the plan's speed, not the scenario's


@pytest.mark.parametrize(
    ("mode", "why"), [("raise", "raised RuntimeError: boom"), ("sleep", "overran its 0.2 s budget")]
)
def test_a_failing_planner_leaves_the_last_plan_then_a_stop_and_says_so(tmp_path, mode, why):
    r = run("straight", "e-mpc", None, [*ON, "planning.budget_s=0.2", f"run.planner={_plugin(tmp_path, mode)}"])
    m = r.metrics
    assert r.status == "ok", r.message
    assert m["plan_failures"] == m["plans"] - 1 and why in m["plan_failure_first"]
    tr = r.trace
    # The first plan, 5 s long, is driven while it lasts; then the car brakes to a stop.
    assert tr[(tr.t_s > 2.0) & (tr.t_s < 4.5)].vx_mps.mean() == pytest.approx(8.0, abs=0.2)
    assert tr.vx_mps.iloc[-1] < 0.5


def test_a_built_in_planner_whose_construction_raises_is_contained(monkeypatch):
    # A third-party planner that asserts in its constructor (commonroad-reactive-planner's time
    # sampling did, on a file of 0.25 s steps): the run brakes along the route and says why.
    from avctl.control import factory

    def broken(scenario, cfg):  # type: ignore[no-untyped-def]
        raise AssertionError("<TimeSampling: lower bound too small>")

    monkeypatch.setitem(factory.PLANNERS, "frenet", broken)
    r = run("straight", "e-mpc", None, [*ON, "run.planner=frenet"])
    m = r.metrics
    assert m["plan_failures"] == m["plans"] > 1
    assert "could not be built (AssertionError: <TimeSampling: lower bound too small>)" in m["plan_failure_first"]
    assert r.trace.vx_mps.iloc[-1] < 0.1  # braked to a stop along the route
