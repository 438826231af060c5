"""The sampling planner (``--planner frenet``, the default for CommonRoad files) on synthetic roads,
judged as CommonRoad judges: a parked car passed in the next lane, a car closing from behind."""

from __future__ import annotations

import json

import pandas as pd
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")
pytest.importorskip("commonroad_dc")

from avctl.cli import main  # noqa: E402
from tests.commonroad_files import Problem, car_obstacle, write_road  # noqa: E402


def _run(tmp_path, file, *args):
    out = tmp_path / "out"
    assert main(["run", str(file), "--out", str(out), "--no-figures", *args]) == 0
    return json.loads((out / "metrics.json").read_text()), pd.read_parquet(out / "trace.parquet")


def test_a_parked_car_is_passed_in_the_next_lane(tmp_path):
    file = write_road(tmp_path / "parked.xml", lanes=2, obstacles=[car_obstacle(50, 80.0, 0.0, static=True)],
                      problems=[Problem(speed=12.0, goal_steps=(0, 300), goal_x=200.0, goal_lane=0)])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    assert m["goal_reached"] is True and m["planner"] == "frenet"
    beside = tr[(tr.x_m > 75.0) & (tr.x_m < 85.0)]
    # Beside the parked car (lane 0, 2 m wide): clear of it, and on the road (lane 1 ends at 5.25 m).
    assert beside.y_m.min() > 1.0 + 0.9 and tr.y_m.max() < 5.25 - 0.9
    assert abs(tr.y_m.iloc[-1]) < 0.3  # back in the goal's lane
    assert tr.vx_mps.min() > 6.0  # passed, not stopped behind


def test_the_lane_planner_stops_behind_the_parked_car_instead(tmp_path):
    file = write_road(tmp_path / "parked.xml", lanes=2, obstacles=[car_obstacle(50, 80.0, 0.0, static=True)],
                      problems=[Problem(speed=12.0, goal_steps=(0, 300), goal_x=200.0, goal_lane=0)])  # fmt: skip
    m, _ = _run(tmp_path, file, "--planner", "lane")
    assert m["goal_reached"] is False and m["solution_valid"] is False


@pytest.mark.parametrize(("lanes", "speed"), [(1, 16.0), (2, 20.0)])
def test_a_car_closing_from_behind_does_not_run_into_ours(tmp_path, lanes, speed):
    # Ours at 8 m/s, the other 30 m behind at 16-20 m/s: recorded, it cannot brake for ours. On one
    # lane ours speeds away; on two it may also make room in the other.
    file = write_road(tmp_path / "behind.xml", lanes=lanes, obstacles=[car_obstacle(51, 5.0, speed)],
                      problems=[Problem(x=40.0, speed=8.0, goal_steps=(0, 250), goal_x=280.0)])  # fmt: skip
    m, _ = _run(tmp_path, file)
    assert m["status"] == "ok" and m["goal_reached"] is True
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    if lanes == 2:  # the lane planner, which sees no one behind, is run into
        m, _ = _run(tmp_path, file, "--planner", "lane")
        assert m["status"] == "collision" and m["ego_at_fault"] is False


def test_the_reactive_planner_is_a_planner_like_any(tmp_path):
    pytest.importorskip("commonroad_rp")
    # Its plans, driven by our controller, to a goal 45 m down the road (how it fares in traffic
    # is bench_planner.py's comparison, on the 14 dev files). Each of its plans takes 0.3-1 s.
    file = write_road(tmp_path / "road.xml", problems=[Problem(speed=10.0, goal_steps=(0, 200), goal_x=45.0)])
    m, tr = _run(tmp_path, file, "--planner", "reactive", "--set", "planning.budget_s=10")
    assert m["planner"] == "reactive" and m["plans"] > 5 and m["plan_failures"] == 0
    assert m["status"] == "ok" and m["goal_reached"] is True and m["solution_valid"] is True
    assert tr.lateral_error_m.abs().max() < 0.1  # its plans, tracked


def test_the_reactive_planner_says_it_needs_a_commonroad_file(tmp_path, capsys):
    pytest.importorskip("commonroad_rp")
    assert main(["run", "straight", "--planner", "reactive", "--out", str(tmp_path), "--no-figures"]) == 2
    assert "CommonRoad files only" in capsys.readouterr().err


def _first_plan(file, *overrides):
    """The frenet planner's first plan of a file as a run makes it, and what it weighed
    (``lat``, ``lon``: its lateral and longitudinal candidates)."""
    import numpy as np

    from avctl.control.factory import build_planner
    from avctl.planning.frenet import FrenetPlanner
    from avctl.planning.interfaces import Observation
    from avctl.planning.prediction import RecordedFutures
    from avctl.settings.run import load_run_config, within_declared
    from avctl.sim.loop import _place, make_plant, scenario_for

    cfg = within_declared(load_run_config(None, list(overrides), str(file)))
    scenario = scenario_for(str(file), cfg)
    planner = build_planner(scenario, cfg)
    weighed = {}
    weigh = FrenetPlanner._weigh

    def spy(self, ps, lim, start, *args):  # type: ignore[no-untyped-def]
        w = weigh(self, ps, lim, start, *args)
        weighed.setdefault("lat", w.lat)  # the first pass's: within the comfort caps, along the route
        weighed.setdefault("lon", w.lon)
        weighed.setdefault("passes", []).append(w)
        return w

    plant = make_plant(cfg, np.random.default_rng(0))
    _place(plant, scenario)
    obs = Observation(0.0, plant.measure(), scenario, RecordedFutures(scenario.traffic), None)
    try:
        FrenetPlanner._weigh = spy  # type: ignore[method-assign]
        plan = planner.plan(obs)
    finally:
        FrenetPlanner._weigh = weigh  # type: ignore[method-assign]
    return plan, planner, cfg, weighed


def test_the_braking_fallback_steers_within_the_declared_cars_rate(tmp_path):
    import numpy as np

    from avctl.planning.frenet import candidate_poses

    # A parked car 10 m ahead at 10 m/s, a free lane beside: nothing brakes in time, so the plan
    # is the fallback. Its braking candidates are those the car can steer, the BMW 320i's 0.4 rad/s
    # at 95 % and the planner's share of it, over the plan's window of 0.3 s.
    file = write_road(tmp_path / "close.xml", lanes=2, obstacles=[car_obstacle(50, 15.0, 0.0, static=True)],
                      problems=[Problem(x=5.0, speed=10.0, goal_steps=(0, 300), goal_x=200.0)])  # fmt: skip
    plan, planner, cfg, w = _first_plan(file, "planning.widen=false")  # the comfort caps' fallback alone
    assert plan.note.startswith("no collision-free candidate")
    assert cfg.nominal.vehicle.steer_rate_max_rad_s == pytest.approx(0.95 * 0.4)
    lat, lon = w["lat"], w["lon"]
    rate = planner.car.curvature_rate_max_1pms * cfg.planning.steer_rate_share
    window = 3
    brakes = np.flatnonzero(lon["brake"])
    steerable = lon["steerable"]
    changes = np.zeros(steerable.shape)
    for i in range(steerable.shape[0]):
        for k, j in enumerate(brakes):
            *_, kappa = candidate_poses(i, lon["s_rel"][j], lon["sd"][j], lon["sdd"][j], lat["sig"][0], lat["dsig"],
                                        lat["x"], lat["y"], lat["th"], lat["kappa"], lat["factor"])  # fmt: skip
            changes[i, k] = np.abs(kappa[window:] - kappa[:-window]).max() / (window * 0.1)
    assert np.all(changes[steerable] <= rate + 1e-9)
    assert (changes > rate).any() and steerable.any()  # some swerves are too quick, some are not
    k = plan.kappa_1pm
    assert np.abs(k[window:] - k[:-window]).max() / (window * 0.1) <= rate + 1e-9  # the one chosen


def _two_way(tmp_path, line, oncoming_car=True):
    """A two-way road, one lane each way (``line`` between them), a parked car in ours at 60 m and,
    when asked, a car coming the other way from 150 m at 10 m/s; ours at 10 m/s, its goal 150 m on
    in its own lane within 25 s."""
    import math

    users = [car_obstacle(50, 60.0, 0.0, static=True)]
    if oncoming_car:
        users.append(car_obstacle(52, 150.0, 10.0, y=3.5, heading=math.pi))
    problem = Problem(x=5.0, speed=10.0, goal_steps=(0, 250), goal_x=150.0, goal_lane=0)
    return write_road(tmp_path / f"two_way_{line}.xml", lanes=2, oncoming=(1,), line=line, obstacles=users,
                      problems=[problem])  # fmt: skip


def test_a_parked_car_is_passed_over_the_oncoming_lane_after_the_oncoming_car(tmp_path):
    m, tr = _run(tmp_path, _two_way(tmp_path, "dashed"))
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    over = tr[tr.y_m > 1.75 - 0.9]  # our footprint over the line
    assert len(over) > 10 and tr.y_m.max() > 2.5
    # Not before the oncoming car has gone by: it was behind us (x falling from 150 at 10 m/s) when
    # we first crossed. Waiting for it, we slowed down, and stopped with room to pull out.
    first = over.iloc[0]
    assert 150.0 - 10.0 * first.t_s < first.x_m
    assert tr.vx_mps.min() < 3.0 and tr.x_m[tr.vx_mps < 3.0].min() < 60.0 - 4.5 / 2 - 4.0
    assert abs(tr.y_m.iloc[-1]) < 0.5  # back in our lane at the goal


def test_with_no_one_coming_the_pass_goes_at_once_and_never_over_a_solid_line(tmp_path):
    m, tr = _run(tmp_path, _two_way(tmp_path, "dashed", oncoming_car=False))
    assert m["solution_valid"] is True and tr.vx_mps.min() > 5.0  # passed without waiting
    m, tr = _run(tmp_path, _two_way(tmp_path, "solid"))
    assert tr.y_m.max() < 1.75 - 0.9 and m["goal_reached"] is False  # it waits behind the parked car
    assert m["goal_miss_reason"] == "blocked by road user 50"


@pytest.mark.parametrize("lanes", [1, 2])
def test_a_window_that_needs_slowing_with_a_car_behind(tmp_path, lanes):
    # Ours at 10 m/s must slow to be in the region (145-155 m) within 12-14 s; a recorded car 30 m
    # behind at 12 m/s cannot brake for ours. With a neighbour lane ours makes way into it and is
    # on time; on one lane no plan within the comfort caps is both free and on time, and within
    # the car's own limits (no headway) it arrives at the window's opening just ahead of the other.
    file = write_road(tmp_path / "behind.xml", lanes=lanes, obstacles=[car_obstacle(51, 5.0, 12.0)],
                      problems=[Problem(x=35.0, speed=10.0, goal_steps=(120, 140), goal_x=150.0)])  # fmt: skip
    m, tr = _run(tmp_path, file)
    assert m["status"] == "ok"  # not run into
    if lanes == 2:
        assert m["solution_valid"] is True, m["solution_invalid_reason"]
        assert tr.y_m.max() > 1.75  # into the other lane, out of its way
    else:
        assert m["solution_valid"] is True, m["solution_invalid_reason"]
        assert m["plans_widened"] > 0 and m["time_to_goal_s"] == pytest.approx(12.0)
        assert tr.vx_mps.min() > 8.0  # kept pace
