"""Why a goal was missed (``goal_miss_reason``), one cause at a time, on synthetic CommonRoad files
(skipped without the CommonRoad extra)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")
pytest.importorskip("commonroad_dc")

from avctl.cli import main  # noqa: E402
from tests.commonroad_files import Problem, car_obstacle, write_road  # noqa: E402
from tests.planning.test_frenet import _run  # noqa: E402
from tests.planning.test_replanning import _plugin  # noqa: E402


def _reason(tmp_path, file, *args):
    m, _ = _run(tmp_path, file, *args)
    assert m["goal_reached"] is False
    return m["goal_miss_reason"]


def test_a_window_that_closes_before_the_quickest_drive_is_unreachable(tmp_path):
    # 200 m in 3 s from 10 m/s: not even at the planner's 3 m/s^2 (about 10.5 s).
    file = write_road(tmp_path / "far.xml", problems=[Problem(speed=10.0, goal_steps=(0, 30), goal_x=200.0)])
    reason = _reason(tmp_path, file)
    assert reason.startswith("unreachable from the start") and "its window closes at 3.0 s" in reason


def test_a_slow_car_ahead_on_one_lane_blocks_the_goal(tmp_path):
    # 5 m/s ahead on a single lane, the goal 150 m on by 9 s: following it, the car is late.
    file = write_road(tmp_path / "slow.xml", obstacles=[car_obstacle(51, 30.0, 5.0)],
                      problems=[Problem(speed=10.0, goal_steps=(0, 90), goal_x=150.0)])  # fmt: skip
    assert _reason(tmp_path, file) == "blocked by road user 51"


def test_a_posted_limit_the_planner_keeps_to_misses_the_window(tmp_path):
    # 10 m/s posted; the goal 200 m on by 12 s asks for more, and the planner is told to keep to the
    # limit. Above it the goal is within reach, and reached.
    problem = Problem(speed=10.0, goal_steps=(0, 120), goal_x=200.0)
    file = write_road(tmp_path / "limit.xml", limit_mps=10.0, problems=[problem])
    assert _reason(tmp_path, file, "--set", "planning.goal_over_speed_limit=false").startswith("the speed limit")
    out = tmp_path / "over"
    assert main(["run", file, "--out", str(out), "--no-figures"]) == 0
    assert json.loads((out / "metrics.json").read_text())["goal_reached"] is True


def test_a_planner_that_fails_makes_the_car_brake_and_says_so(tmp_path):
    file = write_road(tmp_path / "road.xml", problems=[Problem(speed=8.0, goal_steps=(0, 250), goal_x=250.0)])
    reason = _reason(tmp_path, file, "--planner", _plugin(tmp_path, "raise"))
    assert reason.startswith("the planner fell back (") and "the planner raised RuntimeError: boom" in reason


def test_a_run_that_ends_in_a_collision_says_so(tmp_path):
    # The lane planner sees no one behind: a car closing at 20 m/s runs into ours.
    file = write_road(tmp_path / "behind.xml", lanes=2, obstacles=[car_obstacle(51, 5.0, 20.0)],
                      problems=[Problem(x=40.0, speed=8.0, goal_steps=(0, 250), goal_x=280.0)])  # fmt: skip
    assert _reason(tmp_path, file, "--planner", "lane") == "the run ended first (collision)"


def test_a_speed_the_goal_asks_for_that_the_road_does_not_allow(tmp_path):
    # The region at hand, in time, but at 40-41 m/s: the car is in it, not at its speed.
    file = write_road(tmp_path / "fast.xml", problems=[Problem(speed=10.0, goal_steps=(0, 60), goal_x=40.0,
                                                               goal_length=30.0, goal_speed=(40.0, 41.0))])  # fmt: skip
    assert _reason(tmp_path, file) == "in the region in time, outside its speed or orientation"
