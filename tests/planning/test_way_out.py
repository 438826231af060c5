"""Ways out of recorded traffic that does not react (issue 45), on synthetic files: the sampling
planner searches within the comfort caps along every route the goal allows, then within the car's
own limits, before it falls back; CommonRoad's checker judges each solution."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("commonroad_dc")
pytest.importorskip("commonroad_route_planner")

from avctl.cli import main  # noqa: E402
from tests.commonroad_files import (  # noqa: E402
    Problem,
    arc_points,
    car_obstacle,
    path_obstacle,
    write_crossing,
    write_junction,
    write_road,
)


def _run(tmp_path, file):
    out = tmp_path / "out"
    assert main(["run", str(file), "--out", str(out), "--no-figures"]) == 0
    return json.loads((out / "metrics.json").read_text()), pd.read_parquet(out / "trace.parquet")


@pytest.mark.parametrize("lanes", [1, 2])
def test_a_car_behind_that_speeds_up_through_our_lane_is_escaped(tmp_path, lanes):
    # Ours at 8 m/s, its goal to be on the road at 4 s; the other 12 m behind at 8 m/s speeds up at
    # 2.5 m/s^2 to 16 m/s as if ours did: recorded, it drives through where ours is. On one lane
    # ours speeds away, within its own limits (the comfort caps' 3 m/s^2 with a jerk limit are too
    # slow off the mark); on two it makes way into the other.
    behind = path_obstacle(51, [(18.0, 0.0), (400.0, 0.0)], 8.0, accel=2.5, top=16.0)
    file = write_road(tmp_path / "behind.xml", lanes=lanes, obstacles=[behind],
                      problems=[Problem(x=30.0, speed=8.0, goal_steps=(40, 40))])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    if lanes == 1:
        assert m["plans_widened"] > 0 and tr.vx_mps.max() > 12.0  # sped away
    else:
        assert m["plan_fallbacks"] == 0  # a way out at every plan, none the least bad
        assert tr.y_m.max() > 1.75  # into the other lane


def test_a_road_user_that_crosses_is_waited_for(tmp_path):
    # A crossing road: a car on it reaches our path when ours would at its speed (4 s); ours, with
    # its goal beyond the crossing within 6-12 s, lets it by.
    crossing = path_obstacle(52, [(80.0, -48.0), (80.0, 60.0)], 12.0)
    file = write_crossing(tmp_path / "crossing.xml", obstacles=[crossing], goal_box=(140.0, 0.0),
                          problems=[Problem(x=40.0, speed=10.0, goal_steps=(60, 120))])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    front_at_crossing = float(tr.t_s[(tr.x_m > 80.0 - 2.25 - 0.9).idxmax()])  # our front at its lane
    assert front_at_crossing > 4.0 + 0.3  # after it: its rear is past our lane 0.3 s after it arrives


def test_a_road_user_that_crosses_with_a_car_behind_is_crossed_before(tmp_path):
    # The same, with a recorded car 15 m behind at 10 m/s: waiting is being run into. Ours goes first.
    crossing = path_obstacle(52, [(80.0, -48.0), (80.0, 60.0)], 12.0)
    behind = path_obstacle(53, [(25.0, 0.0), (300.0, 0.0)], 10.0)
    file = write_crossing(tmp_path / "crossing.xml", obstacles=[crossing, behind], goal_box=(140.0, 0.0),
                          problems=[Problem(x=40.0, speed=10.0, goal_steps=(60, 120))])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    assert m["plan_fallbacks"] == 0
    rear_past = float(tr.t_s[(tr.x_m > 80.0 + 0.9 + 2.6).idxmax()])  # our rear past its footprint's side
    assert rear_past < 4.0  # before it is on our path


def test_at_a_fork_where_one_branch_is_blocked_the_free_one_is_taken(tmp_path):
    # A fork 60 m on: straight on, a broken-down truck 24 m past it; to the right, a free branch.
    # A recorded car 17 m behind at 14 m/s drives straight on: stopping before the truck is being
    # run into (ours has a goal of time alone, at 6 s). Ours takes the right branch.
    straight = np.column_stack([np.linspace(60.0, 200.0, 71), np.zeros(71)])
    bend = arc_points((60.0, 0.0), 0.0, 50.0, -math.pi / 3)
    out = np.array([math.cos(-math.pi / 3), math.sin(-math.pi / 3)])
    right = np.vstack([bend, bend[-1] + np.outer(np.arange(2.0, 60.0, 2.0), out)])
    truck = car_obstacle(60, 84.0, 0.0, static=True)
    behind = path_obstacle(61, np.vstack([[(5.0, 0.0)], straight]), 14.0)
    file = write_junction(tmp_path / "fork.xml", [straight, right], obstacles=[truck, behind],
                          problems=[Problem(x=22.0, speed=14.0, goal_steps=(60, 60))])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    assert tr.y_m.min() < -8.0 and tr.vx_mps.min() > 8.0  # down the right branch, without stopping


def test_boxed_in_between_a_stopped_car_and_one_closing_from_behind_ours_never_runs_into_the_one_ahead(tmp_path):
    # One lane: a car stands 30 m ahead of ours (10 m/s), another closes from 20 m behind at
    # 16 m/s and does not react. No plan is free of both; the least bad is the one that is not
    # ours at fault: ours stops behind the one standing, and is run into (driving on into the
    # one ahead would delay the first contact: 2.5 s, against 2 s stopping in the room there is).
    ahead = car_obstacle(51, 40.0, 0.0, static=True)
    behind = path_obstacle(52, [(-10.0, 0.0), (400.0, 0.0)], 16.0)
    file = write_road(tmp_path / "boxed.xml", obstacles=[ahead, behind],
                      problems=[Problem(x=10.0, speed=10.0, goal_steps=(60, 60))])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["status"] == "collision" and m["collision_obstacle_id"] == 52, m["message"]
    assert m["collision_from"] == "behind" and m["ego_at_fault"] is False
    assert tr.x_m.max() + 2.3 < 40.0 - 2.25  # ours never reached the standing car's rear
