"""CommonRoad scenario files, written with commonroad-io's own writer and run (skipped without it)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")

from avctl.errors import ScenarioError  # noqa: E402
from avctl.road.library import load_scenario  # noqa: E402
from avctl.sim.loop import run  # noqa: E402
from tests.commonroad_files import car_obstacle, write_scenario  # noqa: E402


def test_route_speed_and_start_come_from_the_file(tmp_path):
    sc = load_scenario(write_scenario(tmp_path / "road.xml"))
    assert sc.name.startswith("ZAM_Avctl")
    # The car starts exactly at the planning problem's pose, 0.3 m off the lane centre: the path
    # begins 3 m behind it and joins the centre line along a tangent curve (no snap back).
    assert sc.initial_pose() == pytest.approx((2.0, 0.3, 0.02))
    assert sc.path.length_m == pytest.approx(201.0 + 80 * np.pi / 3, abs=1.0)
    assert abs(sc.path.project(2.0, 0.3).lateral_error_m) < 0.05  # within the smoothing spline
    assert abs(sc.path.project(80.0, 0.0).lateral_error_m) < 0.01  # joined 3 s of its speed ahead
    assert float(np.max(np.abs(sc.path.curvature_at(np.arange(0.0, 60.0, 0.5))))) < 0.01  # gently
    assert sc.reference_speed(0.0, 10.0) == 16.0 and sc.reference_speed(0.0, 230.0) == pytest.approx(13.9)
    assert float(np.max(sc.path.curvature)) == pytest.approx(1 / 80.0, rel=0.1)


def test_a_commonroad_file_runs_to_its_goal(tmp_path):
    r = run(write_scenario(tmp_path / "road.xml", goal_box=(230.0, 8.0)), "mpc")
    assert r.status == "ok" and "reached the goal" in r.message
    assert r.metrics["goal_reached"] is True and 10.0 < r.metrics["time_to_goal_s"] < 20.0
    assert r.trace.lateral_error_m.abs().iloc[-20:].max() < 0.02  # settled from the 0.3 m start


def test_a_goal_missed_in_its_time_says_so(tmp_path):
    # The goal region must be reached within 3 s, 230 m away: no car does that.
    r = run(write_scenario(tmp_path / "late.xml", goal_box=(230.0, 8.0), goal_steps=(0, 30)), "mpc")
    assert r.metrics["goal_reached"] is False and np.isnan(r.metrics["time_to_goal_s"])
    assert "goal not reached" in r.message


def test_the_speed_reaches_the_goal_in_its_time(tmp_path):
    # 100 m to the goal, to be reached between 8 and 12 s: 10 m/s, whatever the initial speed.
    sc = load_scenario(write_scenario(tmp_path / "timed.xml", speed=16.0, goal_box=(102.0, 0.0), goal_steps=(80, 120)))
    assert sc.reference_speed(0.0, 20.0) == pytest.approx(10.0, rel=0.05)


def test_the_speed_to_a_timed_goal_allows_for_the_launch_from_a_standing_start(tmp_path):
    from avctl.road.commonroad.speed import GOAL_LAUNCH_ACCEL_MPS2, _cruise_to_arrive

    # Closed form: accelerate from v0 at a to v, hold it; the distance covered in T is D.
    d, t, v0, a = 40.0, 10.0, 0.0, GOAL_LAUNCH_ACCEL_MPS2
    v = _cruise_to_arrive(d, t, v0, a)
    assert v > d / t and v * t - (v - v0) ** 2 / (2 * a) == pytest.approx(d)
    assert _cruise_to_arrive(d, t, 6.0, a) == pytest.approx(4.0)  # faster than the average
    # Out of reach at `a`: the uniform acceleration that covers 100 m in 5 s ends at 40 m/s.
    assert _cruise_to_arrive(100.0, 5.0, 0.0, a) == pytest.approx(40.0)
    # From a standing start the 4 m/s average would arrive late; the run is on time.
    file = write_scenario(tmp_path / "launch.xml", speed=0.0, goal_box=(42.0, 0.0), goal_steps=(90, 100))
    on_time = _cruise_to_arrive(40.0, 9.5, 0.0, a)  # the goal's centre 40 m ahead, mid-window
    assert load_scenario(file).reference_speed(0.0, 20.0) == pytest.approx(on_time, rel=0.02)
    r = run(file, "e-mpc")
    assert r.metrics["goal_reached"] is True and 9.0 <= r.metrics["time_to_goal_s"] <= 10.0


def test_a_goal_off_every_lanelet_is_driven_to_unless_it_faces_back(tmp_path):
    # A bay 12 m left of the straight lane, at x = 120 m, facing the lane's way: the path leaves
    # the route 24 m before it and meets it at its orientation.
    file = write_scenario(tmp_path / "bay.xml", speed=8.0, goal_box=(120.0, 12.0), goal_heading=0.0)
    sc = load_scenario(file)
    assert abs(sc.path.project(120.0, 12.0).lateral_error_m) < 0.05
    assert abs(sc.path.project(80.0, 0.0).lateral_error_m) < 0.05  # on the lane until it leaves
    r = run(file, "e-mpc")
    assert r.status == "ok" and r.metrics["goal_reached"] is True
    # The same bay facing back against the approach: no forward drive takes it; the route stays.
    back = load_scenario(write_scenario(tmp_path / "back.xml", goal_box=(120.0, 12.0), goal_heading=np.pi))
    assert abs(back.path.project(120.0, 12.0).lateral_error_m) > 10.0


def test_a_standing_start_drives_off(tmp_path):
    r = run(write_scenario(tmp_path / "stand.xml", speed=0.0, goal_box=(150.0, 0.0)), "e-mpc")
    assert r.status == "ok" and r.metrics["goal_reached"] is True
    assert r.trace.vx_mps.iloc[0] == 0.0 and r.trace.vx_mps.max() > 7.0  # the 30 km/h default


def test_a_start_off_every_lanelet_joins_the_road(tmp_path):
    # 6 m to the right of the lane, heading along it: a joining curve takes the car onto it.
    r = run(write_scenario(tmp_path / "off.xml", start=(10.0, -6.0), goal_box=(150.0, 0.0)), "mpc")
    assert r.status == "ok", r.message
    assert r.metrics["goal_reached"] is True
    assert r.trace.y_m.iloc[0] == pytest.approx(-6.0)
    # On the lane centre: the planner's join, a quintic over up to 5 s of the speed, takes longer
    # than the route's own joining curve.
    late = r.trace[r.trace.x_m > 90.0]
    assert late.y_m.abs().max() < 0.1


ON = ["sim.end_at_goal=false"]
"""The following tests' runs drive on past their goal (a time interval from step 0, reached at once)."""
BOTH = pytest.mark.parametrize("planner", ["lane", "frenet"])
"""The lane's following policy and the sampling planner's gap cost keep the same gaps."""


@BOTH
def test_a_parked_car_ahead_is_stopped_behind_at_the_standstill_distance(tmp_path, planner):
    parked = car_obstacle(50, 80.0, 0.0, static=True)
    on = [*ON, f"run.planner={planner}"]
    r = run(write_scenario(tmp_path / "parked.xml", speed=12.0, obstacles=[parked], limit=None), "mpc", None, on)
    assert r.status == "ok" and "stood still behind road user 50" in r.message
    gap = 80.0 - 2.25 - (r.trace.x_m.iloc[-1] + 1.2 + 0.9)  # the parked car's rear to our front end
    assert gap == pytest.approx(2.0, abs=0.3)
    assert r.metrics["min_gap_m"] == pytest.approx(gap, abs=0.3)


@BOTH
def test_a_slower_car_ahead_is_followed_at_the_time_gap(tmp_path, planner):
    lead = car_obstacle(60, 40.0, 8.0)
    on = [*ON, f"run.planner={planner}"]
    r = run(write_scenario(tmp_path / "follow.xml", speed=14.0, obstacles=[lead], limit=None), "mpc", None, on)
    assert r.status == "ok", r.message
    late = r.trace[(r.trace.t_s > 12.0) & (r.trace.lead_id == 60)]
    assert len(late) > 50
    assert late.vx_mps.mean() == pytest.approx(8.0, rel=0.03)
    headway = (late.lead_gap_m - 2.0) / late.vx_mps  # the time gap beyond the standstill distance
    if planner == "lane":  # the following policy keeps follow.time_gap_s
        assert headway.mean() == pytest.approx(1.8, rel=0.1)
    else:  # a soft cost against the desired speed (planning.weight_gap): a little closer
        assert 1.4 < headway.mean() < 1.9
    assert r.metrics["min_time_headway_s"] > 1.2


@BOTH
def test_a_lead_braking_hard_is_stopped_behind(tmp_path, planner):
    # 25 m ahead at 20 m/s, then braking at 9 m/s^2 to a stop: more than the 2.5 m/s^2 the
    # following policy plans with, so only its stopping bound and the emergency brake save it.
    lead = car_obstacle(80, 2.0 + 2.5 + 2.25 + 25.0, 20.0, brake_at_s=3.0, decel=9.0)
    on = [*ON, f"run.planner={planner}"]
    r = run(write_scenario(tmp_path / "brake.xml", speed=20.0, obstacles=[lead], limit=None), "mpc", None, on)
    assert r.status == "ok", r.message
    assert 1.0 < r.metrics["min_gap_m"] < 2.5 and r.trace.vx_mps.iloc[-1] < 0.1


def test_a_collision_is_detected_and_reported(tmp_path):
    # Following switched off, no planner but the lane's: the car drives into the slower one ahead.
    lead = car_obstacle(70, 30.0, 3.0)
    r = run(
        write_scenario(tmp_path / "crash.xml", speed=14.0, obstacles=[lead], limit=None),
        "mpc",
        overrides=["follow.enabled=false", "run.planner=lane", *ON],
    )
    assert r.status == "collision"
    assert r.metrics["collision_obstacle_id"] == 70 and r.metrics["collision_obstacle_type"] == "car"
    assert r.metrics["ego_at_fault"] is True
    assert "collision with car 70" in r.message


def test_a_standing_car_that_is_run_into_is_not_at_fault(tmp_path):
    # A car reversing down the lane at 3 m/s into ours, which stops for it and stands braked.
    reversing = car_obstacle(71, 30.0, -3.0)
    r = run(write_scenario(tmp_path / "reverse.xml", speed=0.0, obstacles=[reversing], limit=None), "mpc", None, ON)
    assert r.status == "collision" and r.metrics["collision_obstacle_id"] == 71
    assert r.trace.vx_mps.iloc[-1] < 0.1
    assert r.metrics["ego_at_fault"] is False
    assert "the car stood; it was run into" in r.message


def test_bad_commonroad_files(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><nonsense/></commonRoad>")
    with pytest.raises(ScenarioError, match="bad.xml"):
        load_scenario(str(bad))
    backwards = write_scenario(tmp_path / "backwards.xml", start=(30.0, 20.0), heading=np.pi)
    with pytest.raises(ScenarioError, match="backwards.xml.*no lanelet runs the car's way"):
        load_scenario(backwards)


def test_the_cli_writes_a_solution_commonroad_reads_back_and_a_picture(tmp_path):
    from commonroad.common.solution import CommonRoadSolutionReader, VehicleModel

    from avctl.cli import main

    out = tmp_path / "run"
    file = write_scenario(tmp_path / "road.xml", goal_box=(150.0, 0.0))
    code = main(["run", file, "--controller", "mpc", "--out", str(out)])
    assert code == 0
    solution = CommonRoadSolutionReader.open(str(out / "solution.xml"))
    (pps,) = solution.planning_problem_solutions
    assert pps.planning_problem_id == 1 and pps.vehicle_model == VehicleModel.ST
    states = pps.trajectory.state_list
    assert states[0].time_step == 0 and states[0].position[0] == pytest.approx(2.0)
    assert states[-1].position[0] > 145.0  # it drove to the goal
    # CommonRoad's feasibility checker finds every step within its ST model's dynamics.
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad_dc.feasibility.solution_checker import solution_feasible

    scenario, problems = CommonRoadFileReader(file).open()
    assert [ok for ok, *_ in solution_feasible(solution, scenario.dt, problems).values()] == [True]
    assert (out / "scenario.png").stat().st_size > 10_000 and (out / "run.log").is_file()


def _candidate(xy, lane_changes=0):
    from types import SimpleNamespace

    return SimpleNamespace(reference_path=np.asarray(xy, dtype=float), num_lane_change_actions=lane_changes)


def test_the_route_choice_takes_the_corners_the_car_can_brake_for():
    from avctl.road.commonroad.route import _route_key
    from avctl.road.scenario import StartState

    # Two routes from one start heading north: a hairpin of 5 m radius 10 m ahead (70 m long),
    # and a straight road (120 m). The shorter one wins only for a car slow enough to take it.
    a = np.linspace(0.0, np.pi, 40)
    turn = np.column_stack([-5 + 5 * np.cos(a), 10 + 5 * np.sin(a)])
    back = [(-10.0, 10.0 - y) for y in np.arange(1.0, 40.0)]
    hairpin = [*[(0.0, y) for y in np.arange(-3.0, 10.0, 1.0)], *turn, *back]
    straight = [(0.0, y) for y in np.arange(-3.0, 120.0, 1.0)]
    routes = [_candidate(hairpin), _candidate(straight)]
    fast, slow = StartState(0.0, 0.0, np.pi / 2, 14.0), StartState(0.0, 0.0, np.pi / 2, 3.0)
    assert min(routes, key=lambda c: _route_key(c, fast)) is routes[1]
    assert min(routes, key=lambda c: _route_key(c, slow)) is routes[0]
    # A route running across the car's heading is taken last, whatever its length.
    across = _candidate([(x, 0.0) for x in np.arange(-3.0, 30.0, 1.0)])
    assert min([across, routes[0]], key=lambda c: _route_key(c, slow)) is routes[0]


DEV_FILES = __import__("pathlib").Path(__file__).resolve().parents[3] / "shared" / "data" / "commonroad"


@pytest.mark.parametrize("stem", ["ZAM_Loading_Bay-1_1_T", "USA_US101-5_1_T-1", "DEU_Flensburg-10_1_T-1"])
def test_the_collision_judge_finds_what_asking_every_obstacle_finds(stem):
    # The judge's broad phase (each obstacle's box over all time, its steps) leaves out only
    # obstacles the drivability checker, asked for every one, finds no contact with: cars placed
    # on and around every road user, at its own times and between them.
    pytest.importorskip("commonroad_dc")
    import commonroad_dc.pycrcc as pycrcc
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import create_collision_object

    from avctl.road.commonroad import collides_at

    file = DEV_FILES / f"{stem}.xml"
    if not file.is_file():
        pytest.skip("the development files are not beside this checkout")
    sc = load_scenario(str(file))
    cr, _ = CommonRoadFileReader(str(file)).open()
    objects = {o.obstacle_id: create_collision_object(o) for o in cr.obstacles}
    users = {u.id for u in sc.traffic.users}
    step0, dt = sc.goal.step0, sc.goal.dt_s
    rng = np.random.default_rng(7)
    hits = 0
    for obstacle in cr.obstacles:
        if obstacle.obstacle_id not in users:
            continue
        user = next(u for u in sc.traffic.users if u.id == obstacle.obstacle_id)
        for t in [*user.t_s[::5], *(user.t_s[-1:] + 0.3)]:
            t = float(max(t, 0.0) + rng.choice([0.0, 0.1]))
            k = step0 + round(t / dt)
            occupancy = obstacle.occupancy_at_time(k)
            if occupancy is None:
                continue
            shape = occupancy.shape
            points = np.asarray(getattr(shape, "vertices", [shape.center]), dtype=float)
            for _ in range(3):
                px, py = points[rng.integers(len(points))] + rng.normal(scale=2.0, size=2)
                psi, length, width = rng.uniform(-np.pi, np.pi), rng.uniform(2.0, 6.0), rng.uniform(1.0, 2.5)
                got = sc.traffic.collision(t, px, py, psi, length, width)
                ego = pycrcc.RectOBB(0.5 * length, 0.5 * width, psi, px, py)
                want = {oid for oid, obj in objects.items() if oid in users and collides_at(obj, ego, k)}
                assert (got is None) == (not want) and (got is None or got.id in want), (t, px, py)
                hits += bool(want)
    assert hits > 20  # the cars placed did touch road users


@pytest.mark.parametrize("traffic", ["recorded", "sumo"])
def test_recordings_that_repeat_their_first_step_or_are_unsorted_or_single_are_read(tmp_path, traffic):
    if traffic == "sumo":
        pytest.importorskip("commonroad_sumo")
    from tests.commonroad_files import Problem, odd_recording, write_road

    users = [odd_recording(60, 30.0, 8.0, "repeats", y=3.5), odd_recording(61, 60.0, 5.0, "unsorted", y=3.5),
             odd_recording(62, 90.0, 0.0, "single", y=7.0)]  # fmt: skip
    file = write_road(tmp_path / "odd.xml", lanes=3, obstacles=users,
                      problems=[Problem(x=5.0, speed=10.0, goal_steps=(0, 200), goal_x=120.0)])  # fmt: skip
    import json

    from avctl.cli import main

    out = tmp_path / "out"
    assert main(["run", file, "--out", str(out), "--no-figures", "--traffic", traffic]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["goal_reached"] is True and m["solution_valid"] is True, m["solution_invalid_reason"]


def test_a_route_run_on_along_a_successor_at_an_angle_is_blended_to_a_curve_a_car_can_steer():
    # The route planner's line is smoothed, a successor's centre line is not: where they met at
    # 22 deg (DEU_AAH-4), the path turned at 1.7 1/m, which no car steers, and no plan was found.
    import math

    from avctl.road.commonroad.route import BLEND_M, _blended
    from avctl.road.path import Path

    line = np.column_stack([np.linspace(0.0, 20.0, 81), np.zeros(81)])
    turn = math.radians(22.0)
    along = np.linspace(0.0, 20.0, 41)
    onward = line[-1] + np.column_stack([along * math.cos(turn), -along * math.sin(turn)])
    joined = _blended(line, onward)
    assert np.allclose(joined[0], line[0]) and np.allclose(joined[-1], onward[-1])
    steps = np.hypot(*np.diff(joined, axis=0).T)
    assert steps.min() > 1e-3 and steps.max() < 0.6  # no point doubled back, no gap
    path = Path(joined[:, 0], joined[:, 1], smoothing_m=0.01)
    # A 22 deg turn over two blend lengths: about 0.38 rad / 6 m, well within a car's lock.
    assert np.abs(path.curvature).max() < 0.2
    assert np.abs(path.curvature).max() > 0.03  # and it does turn
    kept = line[line[:, 0] < 20.0 - BLEND_M - 1e-6]
    assert np.array_equal(joined[: len(kept)], kept)  # the line itself untouched before the blend
