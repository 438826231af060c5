"""Solutions as CommonRoad judges them: ``avctl run FILE.xml`` writes ``solution.xml`` and records
the verdict of CommonRoad's own checker (``valid_solution``) in ``metrics.json``. The goal is judged
on the scenario's own time steps and ends the run; the car stops before the end of the mapped road;
every planning problem of a file is solved (skipped without the CommonRoad extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("commonroad_dc")
pytest.importorskip("triangle")

from avctl.cli import main  # noqa: E402
from tests.commonroad_files import Problem, car_obstacle, write_road  # noqa: E402


def _run(tmp_path, file, *args):
    out = tmp_path / "out"
    assert main(["run", str(file), "--out", str(out), "--no-figures", *args]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def _solution(out):
    from commonroad.common.solution import CommonRoadSolutionReader

    return CommonRoadSolutionReader.open(str(out / "solution.xml"))


def test_a_goal_of_time_alone_ends_the_run_at_its_step_and_is_valid(tmp_path):
    # "Drive safely until step 30": the run ends there, not at the end of the road.
    file = write_road(tmp_path / "time.xml", length=300.0, problems=[Problem(speed=15.0, goal_steps=(30, 30))])
    out, m = _run(tmp_path, file)
    assert m["status"] == "ok" and m["goal_reached"] is True and m["time_to_goal_s"] == pytest.approx(3.0)
    assert m["sim_time_s"] == pytest.approx(3.0) and "reached the goal at t = 3.00 s" in m["message"]
    (pps,) = _solution(out).planning_problem_solutions
    assert [s.time_step for s in pps.trajectory.state_list] == list(range(31))
    assert m["solution_valid"] is True and m["solution_invalid_reason"] == ""


def test_a_goal_on_a_0_2_s_grid_is_judged_on_that_grid(tmp_path):
    # A 0.2 s scenario step: the goal (a box 80 m ahead, steps 20-40: 4-8 s) holds on the file's
    # own steps, and the solution has one state per 0.2 s.
    problem = Problem(speed=14.0, goal_steps=(20, 40), goal_x=85.0)
    out, m = _run(tmp_path, write_road(tmp_path / "grid.xml", dt=0.2, problems=[problem]))
    assert m["goal_reached"] is True
    k = m["time_to_goal_s"] / 0.2
    assert k == pytest.approx(round(k), abs=1e-9) and 20 <= round(k) <= 40
    (pps,) = _solution(out).planning_problem_solutions
    steps = [s.time_step for s in pps.trajectory.state_list]
    assert steps == list(range(len(steps))) and steps[-1] >= round(k)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]


def test_every_planning_problem_is_solved_and_the_later_cars_meet_the_earlier(tmp_path):
    # Two cars in one lane: problem 2 starts 30 m behind problem 1 and faster; it meets problem 1's
    # car as a road user, follows it, and one solution file holds both.
    problems = [
        Problem(x=40.0, speed=8.0, goal_steps=(60, 60), problem_id=1),
        Problem(x=10.0, speed=14.0, goal_steps=(60, 60), problem_id=2),
    ]
    out, m = _run(tmp_path, write_road(tmp_path / "two.xml", length=400.0, problems=problems))
    assert [p["planning_problem_id"] for p in m["planning_problems"]] == [1, 2]
    assert [p["status"] for p in m["planning_problems"]] == ["ok", "ok"] and m["goals_reached"] == 2
    second = json.loads((out / "problem-2" / "metrics.json").read_text())
    assert second["planning_problem_id"] == 2 and second["min_gap_m"] < 20.0  # it followed the first
    assert sorted(s.planning_problem_id for s in _solution(out).planning_problem_solutions) == [1, 2]
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    for pid in (1, 2):
        assert (out / f"problem-{pid}" / "trace.parquet").is_file()


def test_the_car_stops_before_the_end_of_the_mapped_road(tmp_path):
    import pandas as pd

    # A 120 m road at 15 m/s and a goal of time alone at 20 s: the car stops with its front before
    # the road's end and waits there for its time (standing on the road is what the goal asks).
    file = write_road(tmp_path / "short.xml", length=120.0, problems=[Problem(speed=15.0, goal_steps=(200, 200))])
    out, m = _run(tmp_path, file)
    trace = pd.read_parquet(out / "trace.parquet")
    front = trace.x_m + 1.2 + 0.9  # the paper sedan's bumper ahead of its CG
    assert front.max() < 120.0 - 0.5 and trace.vx_mps.iloc[-1] < 0.05
    assert m["goal_reached"] is True and m["time_to_goal_s"] == pytest.approx(20.0)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    # A goal that closes before the car can get there: the run ends when it has closed, and says so.
    late = write_road(tmp_path / "late.xml", length=120.0, problems=[Problem(speed=15.0, goal_steps=(0, 20),
                                                                             goal_x=100.0)])  # fmt: skip
    _, m = _run(tmp_path, late)
    assert m["goal_reached"] is False and m["sim_time_s"] == pytest.approx(2.1)
    assert m["message"] == "the goal's time window closed at t = 2.00 s, goal not reached"
    # A goal the route does not reach (a bay beside the road that faces back: no forward drive
    # takes it): the car drives to the road's end, stops there, and the status says so.
    bay = Problem(speed=15.0, goal_steps=(0, 400), goal_x=60.0, goal_y=12.0, goal_heading=np.pi)
    out, m = _run(tmp_path, write_road(tmp_path / "bay.xml", length=120.0, problems=[bay]))
    assert m["status"] == "road-end" and "stopped before the end of the mapped road" in m["message"]
    assert m["goal_reached"] is False and m["solution_valid"] is False
    assert m["solution_invalid_reason"].startswith("GoalNotReachedException")
    assert (pd.read_parquet(out / "trace.parquet").x_m + 2.1).max() < 120.0 - 0.5
    # The bay lies off the lanelets: no solution can be valid, and the file says why.
    assert m["solution_impossible"].startswith("the goal region of planning problem 1 lies wholly off the lanelets")


def test_a_collision_makes_the_solution_invalid_with_the_checker_s_reason(tmp_path):
    # Following off, no planner but the lane's: the car drives into the slower one ahead.
    file = write_road(tmp_path / "crash.xml", obstacles=[car_obstacle(70, 30.0, 3.0)],
                      problems=[Problem(speed=14.0, goal_steps=(100, 100))])  # fmt: skip
    _, m = _run(tmp_path, file, "--planner", "lane", "--set", "follow.enabled=false")
    assert m["status"] == "collision" and m["solution_valid"] is False
    assert m["solution_invalid_reason"].startswith("GoalNotReachedException")  # it ended at the collision
    # Driven on through it (collisions not judged by the run), the checker finds the collision.
    _, m = _run(tmp_path, file, "--planner", "lane", "--set", "follow.enabled=false", "--set",
                "sim.judge_collisions=false")  # fmt: skip
    assert m["goal_reached"] is True and m["solution_valid"] is False
    assert m["solution_invalid_reason"].startswith("CollisionException")
    assert "solution_impossible" not in m  # another car would not have run into it


def test_a_file_that_rules_out_every_solution_says_why(tmp_path, capsys):
    # A parked car 2 m ahead of the car's start overlaps it: CommonRoad's checker rejects every
    # solution at its first state, which must be the initial state.
    from commonroad.geometry.shape import Rectangle
    from commonroad.scenario.obstacle import ObstacleType, StaticObstacle
    from commonroad.scenario.state import InitialState

    init = InitialState(time_step=0, position=np.array([32.0, 0.0]), orientation=0.0, velocity=0.0, yaw_rate=0.0,
                        slip_angle=0.0)  # fmt: skip
    parked = StaticObstacle(70, ObstacleType.PARKED_VEHICLE, Rectangle(4.5, 1.8), init)
    problem = Problem(x=30.0, speed=5.0, goal_steps=(30, 30))
    file = write_road(tmp_path / "on.xml", obstacles=[parked], problems=[problem])
    _, m = _run(tmp_path, file)
    assert m["status"] == "collision" and m["solution_valid"] is False  # (the run ended at once)
    assert m["solution_impossible"] == (
        "at its initial state the car of planning problem 1 touches a road user (the checker's collision test)"
    )
    assert f"no solution of this file can be valid: {m['solution_impossible']}" in capsys.readouterr().out


def test_a_goal_without_a_state_rules_out_every_solution_and_says_so(tmp_path):
    # A planning problem whose goal region holds no state at all: nothing reaches it (its reason
    # was "the goal region lies wholly off the lanelets").
    import re
    from pathlib import Path

    file = Path(write_road(tmp_path / "road.xml", problems=[Problem(speed=10.0, goal_steps=(20, 20))]))
    text = file.read_text()
    assert "<goalState>" in text
    file.write_text(re.sub(r"<goalState>.*?</goalState>", "", text, flags=re.S))
    _, m = _run(tmp_path, file, "--set", "scenario.duration_s=3")
    assert m["solution_valid"] is False and m["goal_reached"] is False
    assert m["solution_impossible"] == "the goal of planning problem 1 has no state: nothing can reach it"


@pytest.mark.parametrize(
    "problem",
    [
        Problem(speed=12.0, goal_steps=(0, 0)),  # a goal of time alone, at step 0
        Problem(x=20.0, speed=12.0, goal_steps=(0, 50), goal_x=20.0),  # the start inside the goal's box
    ],
    ids=["step-0", "start-inside"],
)
def test_a_goal_met_at_the_start_ends_the_run_there(tmp_path, problem):
    out, m = _run(tmp_path, write_road(tmp_path / "zero.xml", problems=[problem]), "--animate")
    assert m["status"] == "ok" and m["goal_reached"] is True and m["time_to_goal_s"] == 0.0
    # CommonRoad's checker rejects a single state: the run goes on for one of the file's steps.
    assert m["sim_time_s"] == pytest.approx(0.1)
    assert m["message"] == "reached the goal at t = 0.00 s, the run ended at t = 0.10 s"
    (pps,) = _solution(out).planning_problem_solutions
    assert [s.time_step for s in pps.trajectory.state_list] == [0, 1]
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    assert "outputs_failed" not in m and (out / "run.gif").stat().st_size > 0  # a run of one step animated


def test_a_long_goal_region_is_entered_at_its_speed_inside_its_narrow_window(tmp_path):
    # A region 100 m long (its centre 110 m ahead), a window of 0.1 s at 12 s and a speed window of
    # 0-8 m/s: the region's centre in time asks for 9 m/s, but the goal holds anywhere in the region
    # (the ZAM_Tjunction pattern). The car enters it at the goal's speed, not late and fast.
    problem = Problem(speed=5.0, goal_steps=(120, 121), goal_x=115.0, goal_length=100.0, goal_speed=(0.0, 8.0))
    out, m = _run(tmp_path, write_road(tmp_path / "long.xml", length=400.0, problems=[problem]))
    assert m["goal_reached"] is True and m["time_to_goal_s"] == pytest.approx(12.0)
    assert m["solution_valid"] is True, m["solution_invalid_reason"]


def test_the_solution_declares_the_configured_car_model_and_cost_function(tmp_path):
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad.common.solution import CostFunction, VehicleType
    from commonroad_dc.costs.evaluation import CostFunctionEvaluator

    file = write_road(tmp_path / "road.xml", problems=[Problem(speed=12.0, goal_steps=(0, 100), goal_x=60.0)])
    out, m = _run(tmp_path, file, "--set", "commonroad.vehicle_type=1", "--set", "commonroad.vehicle_model=KS",
                  "--set", "commonroad.cost_function=SM1")  # fmt: skip
    solution = _solution(out)
    assert solution.vehicle_ids == ["KS1"] and solution.cost_ids == ["SM1"]
    assert (m["solution_vehicle"], m["solution_vehicle_model"], m["solution_cost_function"]) == (
        "FORD_ESCORT", "KS", "SM1")  # fmt: skip
    # Feasible for the kinematic model on a straight road, and costed by CommonRoad's evaluator.
    assert m["solution_valid"] is True and m["solution_feasible"] is True, m["solution_invalid_reason"]
    scenario, problems = CommonRoadFileReader(file).open()
    for name, key in (("SM1", "solution_cost"), ("TR1", "cost_tr1")):
        cost = CostFunctionEvaluator(CostFunction[name], VehicleType.FORD_ESCORT).evaluate_solution(
            scenario, problems, solution
        )
        assert m[key] == pytest.approx(cost.total_costs) and m[key] > 0
    assert 0 < m["verdict_s"] < 60


def test_ks_states_pass_the_checkers_feasibility_test_in_a_bend_at_speed():
    """A car on a 50 m circle at 15 m/s that slips (-0.03 rad at its centre of gravity): as the
    kinematic model's states (the point ``b`` behind the centre of gravity moves along the
    orientation written) the Ford Escort's KS model follows it; the body's yaw and centre of
    gravity, written as they are, it does not."""
    from commonroad.common.solution import VehicleType
    from commonroad.scenario.state import KSState
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_dc.feasibility.feasibility_checker import trajectory_feasibility
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    from avctl.report.commonroad_output import declared_steering, kinematic_states

    dt, v, radius, beta = 0.1, 15.0, 50.0, -0.03
    t = np.arange(0.0, 4.0 + 1e-9, dt)
    course = v * t / radius  # the direction the centre of gravity moves
    x, y, psi = radius * np.sin(course), radius * (1 - np.cos(course)), course - beta
    vx, vy, r = np.full_like(t, v * np.cos(beta)), np.full_like(t, v * np.sin(beta)), np.full_like(t, v / radius)

    def feasible(xs, ys, headings, speeds, yaw_rates):  # type: ignore[no-untyped-def]
        delta = declared_steering(1, "KS", dt, speeds, yaw_rates, np.zeros_like(t), np.zeros_like(t))
        states = [KSState(time_step=k, position=np.array([xs[k], ys[k]]), orientation=headings[k],
                          velocity=speeds[k], steering_angle=delta[k]) for k in range(t.size)]  # fmt: skip
        return trajectory_feasibility(Trajectory(0, states), VehicleDynamics.KS(VehicleType.FORD_ESCORT), dt)[0]

    assert feasible(*kinematic_states(1, dt, x, y, psi, vx, vy, r))
    assert not feasible(x, y, psi, np.hypot(vx, vy), r)
    still = kinematic_states(1, dt, x[:1], y[:1], psi[:1], np.zeros(1), np.zeros(1), np.zeros(1))
    assert (still[0][0], still[1][0], still[2][0]) == pytest.approx((x[0], y[0], psi[0]))  # a standing car as it is


def test_a_benchmark_id_sets_the_car_the_model_and_the_cost_together(tmp_path, capsys):
    from avctl.errors import ConfigError
    from avctl.settings.run import declared_metrics, load_run_config

    cfg = load_run_config(None, ["commonroad.benchmark=KS1:TR1"], "file.xml")
    assert declared_metrics(cfg) == {"solution_vehicle": "FORD_ESCORT", "solution_vehicle_model": "KS",
                                     "solution_cost_function": "TR1"}  # fmt: skip
    same = load_run_config(None, ["commonroad.benchmark=st2:jb1", "commonroad.vehicle_type=2"], "file.xml")
    assert (same.commonroad.vehicle_type, same.commonroad.vehicle_model) == (2, "ST")  # agrees: no error
    bench = "commonroad.benchmark="
    cases = [
        ([bench + "KS4:TR1"], "TYPE 1-3"),
        ([bench + "MB1:TR1"], "ST or KS"),
        ([bench + "KS1"], "MODEL TYPE:COST"),
        ([bench + "KS1:XX1"], "one of"),
        ([bench + "KS1:TR1", "commonroad.cost_function=SM1"], "is 'SM1'"),
    ]
    for bad, says in cases:
        with pytest.raises(ConfigError, match=says):
            load_run_config(None, bad, "file.xml")
    # On the command line: the solution declares it, and a bad id is a one-line error, exit 2.
    file = write_road(tmp_path / "road.xml", problems=[Problem(speed=12.0, goal_steps=(0, 100), goal_x=60.0)])
    out, m = _run(tmp_path, file, "--set", "commonroad.benchmark=KS1:SM1")
    assert _solution(out).vehicle_ids == ["KS1"] and _solution(out).cost_ids == ["SM1"]
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    capsys.readouterr()
    assert main(["run", str(file), "--out", str(tmp_path / "bad"), "--set", "commonroad.benchmark=KS9:TR1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "benchmark" in err and len(err.splitlines()) == 1, err


def test_by_default_the_solution_is_the_bmw_single_track_costed_by_time():
    from avctl.settings.run import declared_metrics, load_run_config

    cfg = load_run_config(None, [], "file.xml")
    assert declared_metrics(cfg) == {"solution_vehicle": "BMW_320i", "solution_vehicle_model": "ST",
                                     "solution_cost_function": "JB1"}  # fmt: skip
    mb = load_run_config(None, ["run.plant=commonroad-mb", "plant.commonroad_vehicle=3"], "file.xml")
    assert declared_metrics(mb)["solution_vehicle"] == "VW_VANAGON"  # the car the plant drives


def test_a_commonroad_run_keeps_within_the_declared_cars_limits():
    from avctl.settings.run import load_run_config, within_declared

    cfg = load_run_config(None, ["commonroad.vehicle_type=1", "planning.accel_max_mps2=12"], "file.xml")
    car, kept = cfg.nominal.vehicle, within_declared(cfg)
    # The Ford Escort: 0.91 rad of steering, 0.4 rad/s, 11.5 m/s^2; 95 % of each.
    assert kept.nominal.vehicle.steer_rate_max_rad_s == pytest.approx(0.38)
    assert kept.nominal.vehicle.steer_max_rad == min(car.steer_max_rad, 0.95 * 0.91)
    assert kept.planning.accel_max_mps2 == pytest.approx(0.95 * 11.5)
    assert kept.pid.decel_max_mps2 == min(cfg.pid.decel_max_mps2, 0.95 * 11.5)
    assert kept.commonroad.vehicle_type == 1
    free = within_declared(load_run_config(None, ["commonroad.keep_declared_limits=false"], "file.xml"))
    assert free.nominal.vehicle == car and free.commonroad.vehicle_type == 2


def test_the_car_steers_no_faster_than_the_declared_car_where_it_swerves(tmp_path):
    # A parked car 20 m ahead at 15 m/s, a free lane beside: a quick swerve. Within the BMW 320i's
    # 0.4 rad/s (95 % of it) it is passed, and the solution is feasible; the nominal car's own
    # actuator (1 rad/s) steers faster (measured: 0.65 rad/s).
    problem = Problem(x=5.0, speed=15.0, goal_steps=(0, 200), goal_x=120.0, goal_lane=1)
    parked = car_obstacle(50, 25.0, 0.0, static=True)
    file = write_road(tmp_path / "swerve.xml", lanes=2, obstacles=[parked], problems=[problem])
    _, m = _run(tmp_path, file)
    assert m["steer_rate_max_rad_s"] <= 0.38 + 1e-6
    assert m["solution_valid"] is True and m["solution_feasible"] is True, m["solution_invalid_reason"]
    _, free = _run(tmp_path, file, "--set", "commonroad.keep_declared_limits=false")
    assert free["steer_rate_max_rad_s"] > 0.4


DEV_FILES = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad"
FAST_DEV = ("DEU_Moabit-4_1_T-1", "OSC_Overtake-1_1_T-1")  # a valid solution, and one the checker rejects
SLOW_DEV = sorted(p.stem for p in DEV_FILES.glob("*.xml") if p.stem not in FAST_DEV)


def _verdict_is_the_checkers(tmp_path, stem):
    from tests.commonroad_files import checker_verdicts

    file = DEV_FILES / f"{stem}.xml"
    if not file.is_file():
        pytest.skip("the development files are not beside this checkout")
    out, m = _run(tmp_path, file)
    theirs, ours = checker_verdicts(file, out / "solution.xml")
    assert ours == theirs
    assert checker_verdicts(file, out / "solution.xml", processes=1)[1] == theirs  # a batch's worker's
    assert m["solution_valid"] is (theirs[0] is True)
    assert m["verdict_s"] > 0.0


@pytest.mark.parametrize("stem", FAST_DEV)
def test_the_verdict_over_the_cores_is_the_checkers_own_on_dev_files(tmp_path, stem):
    _verdict_is_the_checkers(tmp_path, stem)


@pytest.mark.slow
@pytest.mark.parametrize("stem", SLOW_DEV)
def test_the_verdict_over_the_cores_is_the_checkers_own_on_every_dev_file(tmp_path, stem):
    _verdict_is_the_checkers(tmp_path, stem)


def test_a_run_without_figures_never_imports_matplotlib_and_a_figure_later_gets_the_real_one(tmp_path):
    # The route planner's debugging plots and the checker's unused pyplot are stand-ins while
    # imported (avctl.imports), and gone after: a later figure in the same process draws.
    import subprocess
    import sys

    file = write_road(tmp_path / "road.xml", length=150.0, problems=[Problem(speed=10.0, goal_steps=(20, 20))])
    script = (
        "import sys\nfrom avctl.cli import main\n"
        f"assert main(['run', {str(file)!r}, '--out', {str(tmp_path / 'out')!r}, '--no-figures']) == 0\n"
        "plots = [m for m in sys.modules if m.startswith('matplotlib') or m.endswith(('utility.visualization', "
        "'mp_renderer'))]\nassert not plots, plots\n"
        "import matplotlib.pyplot as plt\nimport commonroad_route_planner.utility.visualization as vis\n"
        "plt.figure(); assert callable(vis.debug_visualize) and type(vis).__name__ == 'module'\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["solution_valid"] is True


def test_the_top_views_name_our_car_the_road_users_by_kind_the_plans_and_the_goal(tmp_path, monkeypatch):
    # The README's figure: a newcomer tells our car from the parked one and the driving one.
    import avctl.report.animation as animation
    import avctl.report.commonroad_output as output
    from avctl.report import legend

    file = write_road(tmp_path / "legend.xml", lanes=2,
                      obstacles=[car_obstacle(51, 60.0, 0.0, static=True), car_obstacle(52, 30.0, 12.0, y=3.5)],
                      problems=[Problem(speed=10.0, goal_steps=(30, 60), goal_x=60.0, goal_lane=1)])  # fmt: skip
    seen = []
    real = legend.add_legend

    def spy(ax, *args, **kwargs):
        real(ax, *args, **kwargs)
        seen.append([t.get_text() for t in ax.get_legend().get_texts()])

    monkeypatch.setattr(output, "add_legend", spy)
    monkeypatch.setattr(animation, "add_legend", spy)
    out = tmp_path / "out"
    assert main(["run", str(file), "--out", str(out), "--animate"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["goal_reached"] is True and (out / "scenario.png").is_file() and (out / "run.gif").is_file()
    figure, gif = seen
    for labels in (figure, gif):
        assert labels[0] == "our car" and {"parked vehicle", "car", "chosen plan", "candidates", "goal region"} <= set(
            labels
        ), labels
    assert legend.kind_colour("parkedVehicle") != legend.kind_colour("car") != legend.OUR_CAR


def test_a_car_at_rest_keeps_its_side_slip_and_its_stop_passes_the_single_track_check():
    """The step into rest of a hard stop that a corpus file's run wrote (BEL_Aarschot-3_1, from
    0.48 m/s; its states as written): the car rocks back a hair at rest, and ``atan2(v_y, v_x)``
    reads its side slip as -2.94 rad there. The declared steering, which follows the slip's rate
    (:func:`~avctl.report.commonroad_output.declared_steering`), then turns the step before
    otherwise, and the checker finds no input for the step; with the slip held at the last moving
    value it does. A moving car's slip is its own."""
    from commonroad.common.solution import VehicleType
    from commonroad.scenario.state import STState
    from commonroad_dc.feasibility.feasibility_checker import state_transition_feasibility
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    from avctl.report.commonroad_output import REST_SPEED_MPS, held_at_rest

    speed = np.array([0.4776593628665112, 0.014668719623690377])
    raw = np.array([0.22419021984881363, -2.944348074908042])
    held = held_at_rest(raw, speed)
    assert speed[1] < REST_SPEED_MPS and held[1] == raw[0]
    moving = np.array([0.3, 0.2])
    assert np.array_equal(held_at_rest(moving, np.array([0.5, 0.4])), moving)

    def step_feasible(slip, steer_before):  # type: ignore[no-untyped-def]
        before = STState(time_step=26, position=np.array([-263.74297496797294, -203.6026466107516]),
                         orientation=-3.277018050868551,
                         velocity=speed[0], steering_angle=steer_before, yaw_rate=0.07138868605102221,
                         slip_angle=slip[0])  # fmt: skip
        after = STState(time_step=27, position=np.array([-263.7582050668929, -203.60404403588205]),
                        orientation=-3.2749172184551494, velocity=speed[1], steering_angle=0.3779476338980299,
                        yaw_rate=-0.00229863845616872, slip_angle=slip[1])  # fmt: skip
        return bool(state_transition_feasibility(before, after, VehicleDynamics.ST(VehicleType.BMW_320i), 0.1)[0])

    # (the steering before is what declared_steering makes of each slip's course)
    assert step_feasible(held, 0.39922511225711)
    assert not step_feasible(raw, 0.38755736530774254)
