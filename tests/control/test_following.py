"""The following policy on a straight road: who is a lead, who is a crossing target, who is neither."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.control.following import Follower, FollowSettings
from avctl.road.path import Path
from avctl.road.traffic import RoadUser, Traffic

ROAD = Path(np.linspace(0.0, 300.0, 61), np.zeros(61))
FRONT_M, WIDTH_M = 2.5, 1.8


def mover(uid, kind, x0, y0, psi, v, length=2.0, width=0.7, duration=10.0, dt=0.1):
    t = np.arange(0.0, duration, dt)
    return RoadUser(
        uid, kind, length, width, t, x0 + v * t * math.cos(psi), y0 + v * t * math.sin(psi), np.full_like(t, psi),
        np.full_like(t, v),
    )  # fmt: skip


def follower(*users):
    return Follower(FollowSettings(), Traffic(tuple(users)), ROAD, FRONT_M, WIDTH_M)


def test_a_pedestrian_about_to_cross_ahead_is_a_standing_target_where_it_enters():
    # 40 m ahead, 4 m to the left, walking across at 1.5 m/s: it enters the corridor within 3 s.
    walker = mover(1, "pedestrian", 40.0, 4.0, -math.pi / 2, 1.5, length=0.5, width=0.5)
    lead = follower(walker).lead(0.0, 0.0)
    assert lead is not None and lead.user.id == 1 and lead.speed_mps == 0.0
    assert lead.gap_m == pytest.approx(40.0 - FRONT_M - 0.25, abs=0.1)


def test_a_pedestrian_walking_away_from_the_road_is_no_target():
    walker = mover(1, "pedestrian", 40.0, 4.0, math.pi / 2, 1.5, length=0.5, width=0.5)
    assert follower(walker).lead(0.0, 0.0) is None


def test_a_cyclist_riding_along_beside_the_car_is_not_a_standing_target():
    # Just behind the car's reference point, at the lane's edge, slower than the car: the car
    # passes it. Its trajectory enters the corridor ahead of the car's *current* position, which
    # once made it a target to stop for where no stop could help.
    cyclist = mover(2, "bicycle", -2.0, -1.4, 0.0, 7.5)
    assert follower(cyclist).lead(0.0, 0.0) is None


def test_a_cyclist_riding_ahead_in_the_corridor_is_followed_at_its_speed():
    cyclist = mover(2, "bicycle", 30.0, -1.0, 0.0, 5.0)
    lead = follower(cyclist).lead(0.0, 0.0)
    assert lead is not None and lead.speed_mps == pytest.approx(5.0)
    assert lead.gap_m == pytest.approx(30.0 - FRONT_M - 1.0, abs=0.1)


def test_a_crossing_that_enters_beside_the_car_is_no_target():
    # A pedestrian entering the corridor next to the car's side: braking cannot help.
    walker = mover(3, "pedestrian", 1.0, 3.0, -math.pi / 2, 1.5, length=0.5, width=0.5)
    assert follower(walker).lead(0.0, 0.0) is None


def test_a_car_that_may_cross_is_yielded_to_only_in_its_last_second_before_the_corridor():
    # 20 m ahead, 15 m to the left, crossing at 10 m/s: no target while it is more than a second
    # from the corridor (the map does not say who has the right of way); then it is one.
    crosser = mover(4, "car", 20.0, 15.0, -math.pi / 2, 10.0, length=4.5, width=1.8)
    assert follower(crosser).lead(0.0, 0.0, 10.0) is None
    for t in (0.75, 1.5):  # within a second of pulling in, and in the corridor
        lead = follower(crosser).lead(t, 0.0, 10.0)
        assert lead is not None and lead.user.id == 4 and lead.speed_mps == pytest.approx(0.0, abs=1e-9)


def test_a_standing_car_yields_to_a_crossing_it_would_drive_off_into():
    # Standing 5 m before a pedestrian's crossing (in the corridor from 0.8 s to 2.2 s): at its
    # present speed (0) it never gets there, but driving off at the planner's 1.5 m/s^2 it would
    # in 2.6 s, less than a second after the pedestrian has left.
    walker = mover(8, "pedestrian", 5.25 + FRONT_M, 3.0, -math.pi / 2, 2.0, length=0.5, width=0.5)
    lead = follower(walker).lead(0.0, 0.0, 0.0)
    assert lead is not None and lead.user.id == 8


def test_a_pedestrian_that_will_have_crossed_before_the_car_gets_there_is_no_target():
    # 60 m ahead at 10 m/s: the car gets there in ~6 s; the pedestrian crossing 2 m to the left at
    # 2 m/s has left the corridor within 2.5 s.
    walker = mover(7, "pedestrian", 60.0, 2.5, -math.pi / 2, 2.0, length=0.5, width=0.5)
    assert follower(walker).lead(0.0, 0.0, 10.0) is None
    # The same at 25 m/s: the car would be there as it leaves.
    assert follower(walker).lead(0.0, 0.0, 25.0) is not None


def test_a_car_cutting_in_close_is_dropped_behind_gently_unless_safety_asks_for_more():
    # A car cuts in 4 m ahead at 10 m/s while the ego drives 10 m/s: the desired gap is 20 m.
    # The gap's correction alone lowers the followed speed at the gap-recovery rate, not by a
    # braking step (non-reactive traffic behind would run into such a stop).
    s = FollowSettings()
    cut_in = mover(4, "car", 4.0 + FRONT_M + 2.0, 0.0, 0.0, 10.0, length=4.0, width=1.8)
    f = follower(cut_in)
    lead = f.lead(0.0, 0.0, 10.0)
    assert lead is not None and lead.gap_m == pytest.approx(4.0, abs=0.1)
    first = f.speed(lead, 10.0, 0.1)
    assert first == pytest.approx(10.0 - s.gap_recovery_decel_mps2 * 0.1)
    # The same cut-in 1 m ahead, inside the standstill distance: the stopping bound governs.
    close = mover(5, "car", 1.0 + FRONT_M + 2.0, 0.0, 0.0, 10.0, length=4.0, width=1.8)
    g = follower(close)
    bound = math.sqrt(10.0**2 - 2.0 * s.comfort_decel_mps2 * 0.0)  # room = max(1 - d0, 0) = 0
    assert g.speed(g.lead(0.0, 0.0, 10.0), 12.0, 0.1) == pytest.approx(bound, abs=1e-6)
