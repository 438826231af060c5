"""The longitudinal reference: how the planner's speed reaches the pedal law."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from avctl.control.following import Follower, FollowSettings
from avctl.control.interfaces import StepInfo
from avctl.control.longitudinal import SpeedControl
from avctl.control.speed_planner import PlannerSettings, SpeedPlanner
from avctl.road.path import from_curvature
from avctl.road.profile import Profile
from avctl.road.scenario import Scenario
from avctl.road.traffic import Traffic
from avctl.vehicle.plant import Measurement


class Recorder:
    """A pedal law that only remembers what it was asked to track."""

    def reset(self) -> None:
        self.v_ref: list[float] = []

    def pedals(self, ctx):  # type: ignore[no-untyped-def]
        self.v_ref.append(ctx.v_ref_mps)
        return 0.0, 0.0


def measurement(v: float) -> Measurement:
    fields = {f.name: 0.0 for f in dataclasses.fields(Measurement)}
    return Measurement(**{**fields, "vx_mps": v})


def test_a_replan_moves_the_reference_no_faster_than_the_planner_allows():
    """A 40 m bend 100 m ahead, planned for mu 1, then re-planned for mu 0.3 (a friction estimate
    that fell): the bend's speed falls from ~15 to ~9 m/s at once; the reference the pedal law sees
    falls at the planner's deceleration, 2 m/s^2, not in one step (a step kicks the PID's
    derivative into an emergency stop)."""
    path = from_curvature([(150.0, 0.0, 0.0), (60.0, 1 / 40.0, 1 / 40.0)])
    sc = Scenario("bend", "", path, Profile.constant(20.0, "speed"), "s", 30.0, initial_speed_mps=15.0)
    settings = PlannerSettings(decel_max_mps2=2.0)
    planner = SpeedPlanner(sc, settings, mu=1.0)
    law = Recorder()
    follower = Follower(FollowSettings(), Traffic(), path, 2.1, 1.85)
    control = SpeedControl(sc, planner, follower, law, 0.1, 0.0, 5.0)
    s = 120.0
    for k in range(3):
        control.step(measurement(15.0), 0.1 * k, s, StepInfo())
    before = law.v_ref[-1]
    control.plan_with(0.3)
    assert planner.speed(0.3, s) < before - 1.0  # the new plan is a step down ...
    for k in range(3, 43):
        control.step(measurement(15.0), 0.1 * k, s, StepInfo())
    steps = np.diff(law.v_ref[2:])
    assert np.all(steps >= -2.0 * 0.1 - 1e-9)  # ... the reference a ramp
    assert law.v_ref[-1] == pytest.approx(planner.speed(4.2, s), abs=1e-9)  # and then the plan


@pytest.mark.parametrize("window", [1, 3, 7, 41])
def test_the_running_max_is_scipys_maximum_filter(window):
    from scipy.ndimage import maximum_filter1d

    from avctl.control.speed_planner import running_max

    x = np.random.default_rng(3).normal(size=25)
    np.testing.assert_array_equal(running_max(x, window), maximum_filter1d(x, size=window))
