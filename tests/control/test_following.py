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


def parked(uid, x, y, psi, length=4.5, width=1.8):
    one = np.array([0.0])
    return RoadUser(uid, "parkedVehicle", length, width, one, one * 0 + x, one * 0 + y, one * 0 + psi, one * 0)


def test_the_logged_lead_is_the_nearest_in_the_corridor_within_the_lookahead():
    # Road users strewn about a winding road, the car beside its route (passing): the compiled
    # search, which projects only those near enough, finds the one a projection of each finds.
    from avctl.road.path import from_curvature

    road = from_curvature([(60.0, 0.0, 0.0), (80.0, 0.0, 0.02), (80.0, 0.02, -0.03), (100.0, -0.03, 0.0)])
    rng = np.random.default_rng(7)
    stations = rng.uniform(0.0, road.length_m, 16)
    offsets = rng.normal(0.0, 3.0, 16)
    users = []
    for uid, (s, d) in enumerate(zip(stations, offsets, strict=True)):
        x, y = road.position(s)
        h = float(road.heading_at(s))
        users.append(parked(uid, x - d * math.sin(h), y + d * math.cos(h), h + rng.normal(0.0, 0.3)))
    settings = FollowSettings(lookahead_m=60.0)
    follow = Follower(settings, Traffic(tuple(users)), road, FRONT_M, WIDTH_M)
    gaps = []
    for s_ego in np.linspace(0.0, road.length_m - 20.0, 60):
        x, y = road.position(s_ego)
        h = float(road.heading_at(s_ego))
        x_ego, y_ego = x - 1.5 * math.sin(h), y + 1.5 * math.cos(h)
        d_ego = road.project(x_ego, y_ego, s_guess=s_ego, back_m=2.0, ahead_m=60.0).lateral_error_m
        best = None
        for u in users:
            p = road.project(u.x_m[0], u.y_m[0], s_guess=s_ego, back_m=2.0, ahead_m=60.0)
            if not (s_ego < p.s_m < road.length_m + 1.0 and p.s_m <= s_ego + 60.0):
                continue
            rel = u.psi_rad[0] - float(road.heading_at(p.s_m))
            across = 0.5 * (abs(u.width_m * math.cos(rel)) + abs(u.length_m * math.sin(rel)))
            if abs(p.lateral_error_m - d_ego) - across > 0.5 * WIDTH_M + settings.corridor_margin_m:
                continue
            along = 0.5 * (abs(u.length_m * math.cos(rel)) + abs(u.width_m * math.sin(rel)))
            gap = p.s_m - s_ego - FRONT_M - along
            if best is None or gap < best[1]:
                best = (u.id, gap)
        got = follow.ahead(0.0, s_ego, x_ego, y_ego)
        assert (got is None) == (best is None)
        if best is not None:
            gaps.append(best[1])
            assert got.user.id == best[0] and got.gap_m == pytest.approx(best[1], abs=1e-9)
    assert len(gaps) >= 20 and max(gaps) > 40.0  # leads near and far within the lookahead


def test_a_road_user_past_the_lookahead_is_no_lead_even_straight_ahead():
    settings = FollowSettings(lookahead_m=100.0)
    far = Follower(settings, Traffic((parked(1, 250.0, 0.0, 0.0),)), ROAD, FRONT_M, WIDTH_M)
    assert far.ahead(0.0, 10.0, 10.0, 0.0) is None
    near = Follower(settings, Traffic((parked(1, 90.0, 0.0, 0.0),)), ROAD, FRONT_M, WIDTH_M)
    assert near.ahead(0.0, 10.0, 10.0, 0.0).gap_m == pytest.approx(90.0 - 10.0 - FRONT_M - 2.25)


def test_a_standing_car_past_the_lookahead_does_not_slow_the_car():
    # 250 m ahead, standing: beyond the 100 m lookahead it is no lead (its projection would stop at
    # the search's end, 100 m ahead, and cap the speed as if it stood there).
    settings = FollowSettings(lookahead_m=100.0)
    far = Follower(settings, Traffic((parked(1, 250.0, 0.0, 0.0),)), ROAD, FRONT_M, WIDTH_M)
    assert far.lead(0.0, 10.0, 30.0) is None
    near = Follower(settings, Traffic((parked(1, 90.0, 0.0, 0.0),)), ROAD, FRONT_M, WIDTH_M)
    assert near.lead(0.0, 10.0, 30.0).gap_m == pytest.approx(90.0 - 10.0 - FRONT_M - 2.25)
