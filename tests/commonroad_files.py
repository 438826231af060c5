"""CommonRoad files for tests, written with commonroad-io's own writer (import only where
commonroad-io is installed: the test modules skip without it).

* :func:`write_scenario`: one lane, 200 m straight then an 80 m radius bend to the left, a
  MAX_SPEED sign on the bend; one planning problem.
* :func:`write_road`: a straight road of parallel lanes (adjacent, same direction), any time step,
  any number of planning problems.
* :func:`write_junction`: a road that forks into branches; :func:`write_crossing`: two roads that
  cross; :func:`path_obstacle`: a car along any polyline, speeding up or slowing down.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np


def lanelet(centre, width, lid, **kw):
    from commonroad.scenario.lanelet import Lanelet

    d = np.gradient(centre, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], 1)
    n /= np.linalg.norm(n, axis=1)[:, None]
    return Lanelet(centre + n * width / 2, centre, centre - n * width / 2, lid, **kw)


def car_obstacle(oid, x0, speed, dt=0.1, steps=300, static=False, brake_at_s=None, decel=0.0, y=0.0, heading=0.0):
    """A car 4.5 x 1.8 m on the line y = ``y`` at x0, driving at ``speed`` along +x (``heading``
    pi: along -x) (or parked), braking to a stop at ``decel`` [m/s^2] from ``brake_at_s`` on; its
    states every ``dt``."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType, StaticObstacle
    from commonroad.scenario.state import InitialState, KSState
    from commonroad.scenario.trajectory import Trajectory

    shape = Rectangle(4.5, 1.8)
    init = InitialState(time_step=0, position=np.array([x0, y]), orientation=heading, velocity=speed, yaw_rate=0.0,
                        slip_angle=0.0)  # fmt: skip
    if static:
        return StaticObstacle(oid, ObstacleType.PARKED_VEHICLE, shape, init)
    along = math.cos(heading)
    x, v, xs, vs = x0, speed, [], []
    for k in range(steps):
        xs.append(x)
        vs.append(v)
        v_next = max(v - decel * dt, 0.0) if brake_at_s is not None and k * dt >= brake_at_s else v
        x, v = x + along * 0.5 * (v + v_next) * dt, v_next
    states = [
        KSState(time_step=k, position=np.array([xs[k], y]), orientation=heading, velocity=vs[k], steering_angle=0.0)
        for k in range(1, steps)
    ]
    return DynamicObstacle(oid, ObstacleType.CAR, shape, init, TrajectoryPrediction(Trajectory(1, states), shape))


def odd_recording(oid, x0, speed, kind, y=0.0, dt=0.1, steps=100):
    """A car at ``speed`` along +x from x0 whose recording is one that files have: ``"repeats"`` its
    initial time step (the prediction starts there), lists its states ``"unsorted"``, or is a
    ``"single"`` state (no prediction)."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import InitialState, KSState
    from commonroad.scenario.trajectory import Trajectory

    shape = Rectangle(4.5, 1.8)
    init = InitialState(time_step=0, position=np.array([x0, y]), orientation=0.0, velocity=speed, yaw_rate=0.0,
                        slip_angle=0.0)  # fmt: skip
    if kind == "single":
        return DynamicObstacle(oid, ObstacleType.CAR, shape, init, None)
    first = 0 if kind == "repeats" else 1
    states = [KSState(time_step=k, position=np.array([x0 + speed * dt * k, y]), orientation=0.0, velocity=speed,
                      steering_angle=0.0) for k in range(first, steps)]  # fmt: skip
    if kind == "unsorted":
        states[3], states[5] = states[5], states[3]
    return DynamicObstacle(oid, ObstacleType.CAR, shape, init, TrajectoryPrediction(Trajectory(first, states), shape))


def _write(path, sc, problems) -> str:
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no lanelet type": the default is fine here
        CommonRoadFileWriter(
            sc, problems, "avctl", "tests", "synthetic", set(), file_format=FileFormat.XML
        ).write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return str(path)


def _goal_state(goal_steps, goal_box=None, goal_heading=None, box_size=(6.0, 3.5)):
    from commonroad.common.util import AngleInterval, Interval
    from commonroad.geometry.shape import Rectangle
    from commonroad.scenario.state import CustomState

    state = CustomState(time_step=Interval(*goal_steps))
    if goal_box is not None:
        state = CustomState(
            time_step=Interval(*goal_steps), position=Rectangle(*box_size, np.array(goal_box), goal_heading or 0.0)
        )
        if goal_heading is not None:
            state.orientation = AngleInterval(goal_heading - 0.3, goal_heading + 0.3)
    return state


def write_scenario(
    path,
    start=(2.0, 0.3),
    speed=16.0,
    limit="13.9",
    obstacles=(),
    goal_box=None,
    goal_steps=(0, 200),
    heading=0.02,
    goal_heading=None,
    light=False,
):
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.state import InitialState
    from commonroad.scenario.traffic_sign import TrafficSign, TrafficSignElement, TrafficSignIDGermany

    x = np.linspace(0, 200, 101)
    straight = np.stack([x, 0 * x], 1)
    a = np.linspace(0, np.pi / 3, 31)
    bend = np.stack([200 + 80 * np.sin(a), 80 - 80 * np.cos(a)], 1)  # R = 80 m to the left
    sc = Scenario(dt=0.1, scenario_id=ScenarioID(map_name="Avctl", map_id=1))
    sc.lanelet_network.add_lanelet(lanelet(straight, 3.5, 1, successor=[2]))
    sc.lanelet_network.add_lanelet(lanelet(bend, 3.5, 2, predecessor=[1]))
    if limit is not None:
        sign = TrafficSign(
            10, [TrafficSignElement(TrafficSignIDGermany.MAX_SPEED, [limit])], {2}, np.array([200.0, -2])
        )
        sc.lanelet_network.add_traffic_sign(sign, {2})
    if light:  # a traffic light at the bend's start, green throughout
        from commonroad.scenario.traffic_light import (
            TrafficLight,
            TrafficLightCycle,
            TrafficLightCycleElement,
            TrafficLightState,
        )

        cycle = TrafficLightCycle([TrafficLightCycleElement(TrafficLightState.GREEN, 1000)])
        sc.lanelet_network.add_traffic_light(TrafficLight(20, np.array([200.0, -2.0]), cycle), {1})
    for o in obstacles:
        sc.add_objects(o)
    init = InitialState(
        time_step=0, position=np.array(start), orientation=heading, velocity=speed, yaw_rate=0.0, slip_angle=0.0
    )
    goal = _goal_state(goal_steps, goal_box, goal_heading)
    return _write(path, sc, PlanningProblemSet([PlanningProblem(1, init, GoalRegion([goal]))]))


@dataclass(frozen=True)
class Problem:
    """A planning problem on :func:`write_road`: the start (x, lane index, speed) and the goal
    (time steps, and a box ``goal_length`` long at ``goal_x`` centred in ``goal_lane`` or ``goal_y``
    from lane 0's centre, when given, facing ``goal_heading`` +- 0.3 rad when given; a speed
    interval when given)."""

    x: float = 5.0
    lane: int = 0
    speed: float = 15.0
    goal_steps: tuple[int, int] = (0, 100)
    goal_x: float | None = None
    goal_lane: int | None = None
    goal_y: float | None = None
    goal_heading: float | None = None
    problem_id: int = 1
    goal_length: float = 10.0
    goal_speed: tuple[float, float] | None = None


def write_road(path, lanes=1, length=300.0, dt=0.1, obstacles=(), problems=(Problem(),), width=3.5, limit_mps=None,
               oncoming=(), line=None):  # fmt: skip
    """A straight road along +x of ``lanes`` parallel lanes ``width`` apart (lane 0 centred on
    y = 0, the others to its left, each the adjacent of the next, all driven along +x but the
    ``oncoming`` ones, driven along -x), with a MAX_SPEED sign of ``limit_mps`` on every lane when
    given, and the line markings ``line`` ("dashed", "solid") between lanes when given."""
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.state import InitialState

    x = np.linspace(0.0, length, max(3, int(length / 2.0) + 1))
    sc = Scenario(dt=dt, scenario_id=ScenarioID(map_name="AvctlRoad", map_id=lanes))
    from commonroad.common.common_lanelet import LineMarking

    for i in range(lanes):
        back = i in oncoming
        neighbours = {}
        # Seen from a lane driven along -x, its left is the road's right (-y).
        toward_low, toward_high = ("left", "right") if back else ("right", "left")
        if i > 0:
            neighbours[f"adjacent_{toward_low}"] = 100 + i - 1
            neighbours[f"adjacent_{toward_low}_same_direction"] = (i - 1 in oncoming) == back
        if i < lanes - 1:
            neighbours[f"adjacent_{toward_high}"] = 100 + i + 1
            neighbours[f"adjacent_{toward_high}_same_direction"] = (i + 1 in oncoming) == back
        if line is not None:
            marking = LineMarking(line)
            if i > 0:
                neighbours[f"line_marking_{toward_low}_vertices"] = marking
            if i < lanes - 1:
                neighbours[f"line_marking_{toward_high}_vertices"] = marking
        centre = np.stack([x, np.full_like(x, i * width)], 1)
        sc.lanelet_network.add_lanelet(lanelet(centre[::-1] if back else centre, width, 100 + i, **neighbours))
    if limit_mps is not None:
        from commonroad.scenario.traffic_sign import TrafficSign, TrafficSignElement, TrafficSignIDGermany

        element = TrafficSignElement(TrafficSignIDGermany.MAX_SPEED, [f"{limit_mps:g}"])
        ids = {100 + i for i in range(lanes)}
        sc.lanelet_network.add_traffic_sign(TrafficSign(10, [element], ids, np.array([0.0, -width])), ids)
    for o in obstacles:
        sc.add_objects(o)
    pps = []
    for p in problems:
        init = InitialState(time_step=0, position=np.array([p.x, p.lane * width]), orientation=0.0, velocity=p.speed,
                            yaw_rate=0.0, slip_angle=0.0)  # fmt: skip
        y = (p.lane if p.goal_lane is None else p.goal_lane) * width if p.goal_y is None else p.goal_y
        box = None if p.goal_x is None else (p.goal_x, y)
        goal = _goal_state(p.goal_steps, box, p.goal_heading, box_size=(p.goal_length, width))
        if p.goal_speed is not None:
            from commonroad.common.util import Interval

            goal.velocity = Interval(*p.goal_speed)
        pps.append(PlanningProblem(p.problem_id, init, GoalRegion([goal])))
    return _write(path, sc, PlanningProblemSet(pps))


def path_obstacle(oid, points, speed, accel=0.0, top=math.inf, dt=0.1, steps=300, start_step=0):
    """A car 4.5 x 1.8 m along the polyline ``points`` (in driving order) from its first point,
    from ``speed`` at ``accel`` [m/s^2] to ``top`` [m/s] (down to a stop when ``accel`` < 0), its
    states every ``dt`` from time step ``start_step``; it does not react to anyone."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import InitialState, KSState
    from commonroad.scenario.trajectory import Trajectory

    pts = np.asarray(points, dtype=float)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    heading = np.arctan2(*np.diff(pts, axis=0).T[::-1])
    s, v, states = 0.0, speed, []
    for _ in range(steps):
        seg = min(int(np.searchsorted(arc, s, side="right")) - 1, len(heading) - 1)
        xy = np.array([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])])
        states.append((xy, float(heading[max(seg, 0)]), v))
        v_next = min(max(v + accel * dt, 0.0), top)
        s, v = s + 0.5 * (v + v_next) * dt, v_next
    shape = Rectangle(4.5, 1.8)
    (xy0, h0, v0), rest = states[0], states[1:]
    init = InitialState(time_step=start_step, position=xy0, orientation=h0, velocity=v0, yaw_rate=0.0, slip_angle=0.0)
    trajectory = Trajectory(start_step + 1, [KSState(time_step=start_step + 1 + k, position=xy, orientation=h,
                                                     velocity=vk, steering_angle=0.0)
                                             for k, (xy, h, vk) in enumerate(rest)])  # fmt: skip
    return DynamicObstacle(oid, ObstacleType.CAR, shape, init, TrajectoryPrediction(trajectory, shape))


def arc_points(start, heading, radius, angle, step=1.0):
    """Points along a circular arc from ``start`` leaving at ``heading`` [rad], turning ``angle``
    [rad] (positive: to the left) on ``radius`` [m]."""
    n = max(3, int(abs(angle) * radius / step) + 1)
    a = np.linspace(0.0, angle, n)
    side = 1.0 if angle > 0 else -1.0
    cx = start[0] - side * radius * math.sin(heading)
    cy = start[1] + side * radius * math.cos(heading)
    phi = heading - side * math.pi / 2 + a
    return np.column_stack([cx + radius * np.cos(phi), cy + radius * np.sin(phi)])


def write_junction(path, branches, obstacles=(), problems=(Problem(),), width=3.5, dt=0.1, approach=60.0):
    """A road along +x from x = 0 to ``approach``, then ``branches`` (each a polyline from its end,
    as :func:`arc_points` and straight pieces make them: successors of the approach lanelet, lanelet
    ids 201, 202, ...), ``width`` wide; lanelet 100 the approach."""
    from commonroad.scenario.scenario import Scenario, ScenarioID

    sc = Scenario(dt=dt, scenario_id=ScenarioID(map_name="AvctlJunction", map_id=len(branches)))
    x = np.linspace(0.0, approach, max(3, int(approach / 2.0) + 1))
    ids = [201 + i for i in range(len(branches))]
    sc.lanelet_network.add_lanelet(lanelet(np.stack([x, 0 * x], 1), width, 100, successor=ids))
    for lid, centre in zip(ids, branches, strict=True):
        sc.lanelet_network.add_lanelet(lanelet(np.asarray(centre, dtype=float), width, lid, predecessor=[100]))
    return _write_along_x(path, sc, obstacles, problems, lambda p: _goal_state(p.goal_steps))


def write_crossing(path, obstacles=(), problems=(Problem(),), width=3.5, dt=0.1, at=80.0, length=200.0,
                   goal_box=None):  # fmt: skip
    """A road along +x (lanelet 100, 0 to ``length``) crossed at x = ``at`` by a road along +y
    (lanelet 300, from y = -60 to 60), neither the other's neighbour: a junction without a turn;
    the goal a box (x, y) when given, else time alone."""
    from commonroad.scenario.scenario import Scenario, ScenarioID

    sc = Scenario(dt=dt, scenario_id=ScenarioID(map_name="AvctlCrossing", map_id=1))
    x = np.linspace(0.0, length, max(3, int(length / 2.0) + 1))
    sc.lanelet_network.add_lanelet(lanelet(np.stack([x, 0 * x], 1), width, 100))
    y = np.linspace(-60.0, 60.0, 61)
    sc.lanelet_network.add_lanelet(lanelet(np.stack([np.full_like(y, at), y], 1), width, 300))
    return _write_along_x(path, sc, obstacles, problems,
                          lambda p: _goal_state(p.goal_steps, goal_box, None, box_size=(10.0, width)))  # fmt: skip


def _write_along_x(path, sc, obstacles, problems, goal_of):
    """``sc`` with ``obstacles``, and ``problems`` whose cars start on y = 0 heading +x, each goal
    ``goal_of(problem)``, written to ``path``."""
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.state import InitialState

    for o in obstacles:
        sc.add_objects(o)
    pps = []
    for p in problems:
        init = InitialState(time_step=0, position=np.array([p.x, 0.0]), orientation=0.0, velocity=p.speed,
                            yaw_rate=0.0, slip_angle=0.0)  # fmt: skip
        pps.append(PlanningProblem(p.problem_id, init, GoalRegion([goal_of(p)])))
    return _write(path, sc, PlanningProblemSet(pps))


CHECKER_CRASHED = ("ChildCrashed", "the checker died of a signal")
""":func:`checker_verdicts`' answer for a judge that crashed."""


def checker_verdicts(file, solution_xml, processes=2):
    """``valid_solution`` of commonroad-drivability-checker and avctl's (its feasibility test over
    ``processes`` cores), on a file's solution, each as what a user sees of it: (valid, per planning
    problem (feasible, the reconstructed inputs' values)), or the exception's class and message."""
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad.common.solution import CommonRoadSolutionReader
    from commonroad_dc.feasibility import solution_checker

    from avctl.forking import ChildCrashed, contained
    from avctl.report import commonroad_verdict

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cr, problems = CommonRoadFileReader(str(file)).open()
    solution = CommonRoadSolutionReader.open(str(solution_xml))
    out = []

    def ours(cr, problems, solution):  # as avctl's verdict runs it
        feasibility = commonroad_verdict.Feasibility(solution, cr.dt, problems, processes)
        try:
            return commonroad_verdict.valid_solution(cr, problems, solution, feasibility)
        finally:
            feasibility.cancel()

    def verdict_of(judge):  # type: ignore[no-untyped-def]
        try:
            valid, results = judge(cr, problems, solution)
        except solution_checker.SolutionCheckerException as exc:
            return type(exc).__name__, str(exc)
        except Exception as exc:  # noqa: BLE001 - the checker's own failure (its feasibility optimiser
            # raises on some generated cars) is no verdict: both judges must fail alike
            return "checker raised", type(exc).__name__
        inputs = {
            pid: (ok, [tuple(sorted(vars(u).items())) for u in checked.state_list])
            for pid, (ok, checked, _) in results.items()
        }
        return valid, inputs

    for judge in (solution_checker.valid_solution, ours):
        # In a forked child, as avctl runs it: the checker can die of a segmentation fault
        # building a generated map's road boundary, and would take the test's worker with it.
        try:
            out.append(contained(lambda judge=judge: verdict_of(judge)))
        except ChildCrashed:
            out.append(CHECKER_CRASHED)
    return out
