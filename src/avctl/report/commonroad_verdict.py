"""CommonRoad's own verdict on a run's solution, and what it costs (:func:`judge_solution`).

The verdict is ``valid_solution``'s of commonroad-drivability-checker, the benchmark's acceptance
test, by construction: its tests are called as it calls them, in its order. Only its feasibility
test, which is most of its time (it reconstructs each step's input by a numerical minimisation,
about 10-45 ms a step as the checker ships, 3-7 ms here), runs over the cores the run has: the steps
are independent of each other, so the trajectory is cut into consecutive pieces, each piece is
tested by the checker's own ``trajectory_feasibility`` in a forked child
(:class:`avctl.forking.ForkedMap`; on one core, the whole trajectory here), and the pieces' answers
are joined as its loop would have: feasible when every step is, else the inputs up to the first
infeasible step. The declared model is the checker's own class with its right-hand side compiled,
equal bit for bit (:mod:`avctl.report.checker_models`: the test in a third of the time). Where a
piece raises, or the solution holds inputs rather than states, the checker's ``solution_feasible``
runs as it is. The costs are computed meanwhile.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from avctl.forking import ForkedMap, cores
from avctl.imports import solution_checker
from avctl.report.commonroad_output import declared
from avctl.sim.result import RunResult

LOG = logging.getLogger("avctl.commonroad")
PIECES_PER_PROCESS = 3
"""Pieces a trajectory's feasibility test is cut into, per process (a balance of the steps' unequal costs)."""


@dataclass(frozen=True)
class Verdict:
    """CommonRoad's own verdict on a solution, and what it costs (:func:`judge_solution`)."""

    valid: bool | None
    """``valid_solution`` accepts it: the benchmark's acceptance test; None where the checker could
    not judge it (``unjudgeable`` says why)."""
    reason: str
    """Why not: the checker's exception class and message, or the first infeasible step ("" when valid)."""
    impossible: str
    """When not valid, why no solution of the file can be (:func:`_impossible`), or ""."""
    feasible: bool | None
    """The checker's feasibility test (``solution_feasible``) on every planning problem's trajectory,
    also where another test failed first; None where the test itself failed, or where no solution
    of the file can be valid."""
    costs: dict[str, float]
    """The solution's cost by ``commonroad_dc.costs`` for its own cost function and for TR1 (NaN
    where the evaluator fails on the trajectory)."""
    seconds: float
    """The verdict's own wall time [s] (the feasibility test is most of it)."""
    unjudgeable: str = ""
    """Why the checker gave no verdict: it raised an error of its own (not one of its verdicts, as
    GEOS's topology errors and Triangle's internal errors on some maps), crashed, or ran past the
    file's time limit; "" when it judged."""
    timed_out: bool = False
    """The checker ran past the file's time limit (and was stopped)."""

    def metrics(self, cost_function: str) -> dict[str, Any]:
        """The run's metrics of this verdict (``solution_valid``, ``solution_feasible``,
        ``solution_cost``, ``cost_tr1``, ...)."""
        out: dict[str, Any] = {"solution_valid": self.valid, "solution_invalid_reason": self.reason,
                               "solution_feasible": self.feasible, "solution_cost": self.costs.get(cost_function),
                               "cost_tr1": self.costs.get("TR1"), "verdict_s": self.seconds}  # fmt: skip
        if self.impossible:
            out["solution_impossible"] = self.impossible
        if self.unjudgeable:
            out["solution_unjudgeable"] = self.unjudgeable
        return out


def unjudgeable(why: str, seconds: float, costs: dict[str, float] | None = None, timed_out: bool = False) -> Verdict:
    """The verdict the checker could not give, and ``why``."""
    return Verdict(None, "", "", None, costs or {}, seconds, why, timed_out)


def judge_solution(result: RunResult, solution_xml: Path, processes: int | None = None,
                   deadline: float | None = None) -> Verdict:  # fmt: skip
    """CommonRoad's own verdict on a written solution (``valid_solution`` of
    commonroad-drivability-checker, the benchmark's acceptance test: every planning problem solved,
    each goal reached, the start at the initial state, no collision with a road user or the road
    boundary, every step feasible for the solution's vehicle model) against the scenario the run
    read, its feasibility test on its own, and its costs (:class:`Verdict`); the feasibility test on
    ``processes`` cores (default: all this process may run on; see the module doc). The checker runs
    in a forked child (:func:`avctl.forking.contained`), stopped at ``deadline`` (a
    ``time.monotonic()`` time; on one map of 200 its road-boundary test never returns). Where it
    raises an error that is none of its verdicts, crashes (its road boundary's construction can die
    of a segmentation fault) or runs out of time, the verdict is :func:`unjudgeable`, and why."""
    from avctl.forking import ChildCrashed, ChildTimedOut, contained

    processes = cores() if processes is None else max(1, processes)
    solution_checker()  # here, not in the child: a batch's worker imports it once, not once a file
    t0 = time.perf_counter()
    parent = os.getpid()

    def work() -> Verdict:
        if os.getpid() != parent:  # in the child: Triangle's and GEOS's own prints name no file, and
            _silence_native_output()  # what they say reaches the verdict as the error they raise
        return _judge(result, solution_xml, processes)

    try:
        return contained(work, deadline)
    except ChildCrashed as exc:
        return unjudgeable(f"CommonRoad's solution checker {exc}", time.perf_counter() - t0)
    except ChildTimedOut as exc:
        return unjudgeable(f"CommonRoad's solution checker {exc}", time.perf_counter() - t0, timed_out=True)


def _silence_native_output() -> None:
    """Point this process's C-level stdout and stderr at the null device."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    os.close(null)


def _judge(result: RunResult, solution_xml: Path, processes: int) -> Verdict:
    from commonroad.common.solution import CommonRoadSolutionReader
    from commonroad_dc.feasibility.solution_checker import SolutionCheckerException

    t0 = time.perf_counter()
    cr, problems, _ = result.extras["scenario"].source
    solution = CommonRoadSolutionReader.open(str(solution_xml))
    cr, problems, solution = near_origin(cr, problems, solution)
    feasibility = Feasibility(solution, cr.dt, problems, processes)  # on the other cores from now
    try:
        costs = solution_costs(cr, problems, solution, (declared(result)[2], "TR1"))
        try:
            valid, checked = valid_solution(cr, problems, solution, feasibility)
        except SolutionCheckerException as exc:
            cause = f" ({type(exc.__cause__).__name__})" if exc.__cause__ is not None else ""
            why = f"{type(exc).__name__}: {' '.join(str(exc).split())}{cause}"
            impossible = _impossible(cr, problems, solution)
            # Where no solution can be valid, its feasibility is moot (and a long stand costs the
            # test a second a step: 196 s on ZAM_Loading_Bay).
            feasible = None if impossible else _feasible(feasibility)
            return Verdict(False, why, impossible, feasible, costs, time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001 - the checker's own failure on the map: no verdict, and why
            why = f"CommonRoad's solution checker raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            return unjudgeable(why, time.perf_counter() - t0, costs)
    finally:
        feasibility.cancel()
    why = "" if valid else "Invalid: the checker gave no reason"
    for pid, (ok, inputs, _) in checked.items():
        if not ok:
            step = len(inputs.state_list) if inputs is not None else 0
            why = f"Infeasible: planning problem {pid} is not feasible for its vehicle model at step {step}"
            break
    feasible = all(ok for ok, _, _ in checked.values())
    return Verdict(bool(valid), why, "", feasible, costs, time.perf_counter() - t0)


FAR_FROM_ORIGIN_M = 1e5
"""A map whose planning problems start farther than this from its origin (UTM coordinates) is
judged moved to the first start: the checker's road-boundary triangulation crashes (SIGSEGV) on
such coordinates (DEU_Frankfurt of the competition's interactive set), and every test it makes
is the same for a map, its problems and a solution moved together."""


def near_origin(cr: Any, problems: Any, solution: Any) -> tuple[Any, Any, Any]:
    """The scenario, planning problems and solution moved together by the first start's position
    where that is beyond :data:`FAR_FROM_ORIGIN_M`, else as they are."""
    starts = [np.asarray(p.initial_state.position, dtype=float) for p in problems.planning_problem_dict.values()]
    if not starts or np.max(np.abs(starts[0])) <= FAR_FROM_ORIGIN_M:
        return cr, problems, solution
    shift = -starts[0]
    cr, problems, solution = copy.deepcopy(cr), copy.deepcopy(problems), copy.deepcopy(solution)
    cr.translate_rotate(shift, 0.0)
    problems.translate_rotate(shift, 0.0)
    for pp in solution.planning_problem_solutions:
        for state in pp.trajectory.state_list:
            state.position = np.asarray(state.position, dtype=float) + shift
    return cr, problems, solution


def _feasible(feasibility: Feasibility) -> bool | None:
    """The checker's feasibility test of every planning problem's trajectory (None where it fails)."""
    from commonroad_dc.feasibility.solution_checker import SolutionCheckerException

    try:
        return all(ok for ok, _, _ in feasibility.results().values())
    except SolutionCheckerException:  # the trajectory cannot be tested (as the checker itself raises)
        return None


def solution_costs(cr: Any, problems: Any, solution: Any, names: tuple[str, ...]) -> dict[str, float]:
    """A solution's total cost by ``commonroad_dc.costs`` (the benchmark's ranking) for each cost
    function of ``names`` (NaN where its evaluator fails on the trajectory, logged)."""
    from commonroad.common.solution import CostFunction, VehicleType

    solution_checker()  # its route matcher imports pyplot and a renderer for a debugging plot
    from commonroad_dc.costs.evaluation import CostFunctionEvaluator

    vehicle = VehicleType(int(solution.vehicle_ids[0][-1]))
    out = {}
    for name in dict.fromkeys(names):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cost = CostFunctionEvaluator(CostFunction[name], vehicle).evaluate_solution(cr, problems, solution)
            out[name] = float(cost.total_costs)
        except Exception as exc:  # noqa: BLE001 - the evaluator's failure on a trajectory: no cost, said so
            LOG.warning("cost %s not evaluated: %s: %s", name, type(exc).__name__, str(exc)[:200])
            out[name] = math.nan
    return out


def _impossible(cr: Any, problems: Any, solution: Any) -> str:
    """Why CommonRoad's checker rejects every solution of the file, whatever the car does, or "":
    a planning problem's car touches a road user or leaves the road at its initial state (the
    checker's own collision and boundary tests of the solution cut to its first state, which the
    checker requires to be the initial state), its goal has no state (the checker's goal test finds
    none reached), or its goal region lies wholly off the lanelets while the car starts on them (on
    the way, at the speeds a car drives, the car's rectangle crosses the road's boundary, which the
    checker collides)."""
    from commonroad.common.solution import Solution
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_dc.feasibility.solution_checker import CollisionException, boundary_collision, obstacle_collision
    from shapely.geometry import Point

    first = []
    for pp in solution.planning_problem_solutions:
        start = pp.trajectory.state_list[0]
        first.append(copy.copy(pp))
        first[-1].trajectory = Trajectory(start.time_step, [start])
    for test, what, name in (
        (obstacle_collision, "touches a road user", "collision"),
        (boundary_collision, "is off the road", "road boundary"),
    ):
        try:
            test(cr, problems, Solution(solution.scenario_id, first))
        except CollisionException as exc:
            pid = str(exc).split()[-1]
            return f"at its initial state the car of planning problem {pid} {what} (the checker's {name} test)"
    road = _road_area(cr)
    for pid, problem in problems.planning_problem_dict.items():
        if not problem.goal.state_list:
            return f"the goal of planning problem {pid} has no state: nothing can reach it"
        goal = problem.goal.state_list  # reached in any one of them
        if not all(getattr(st, "position", None) is not None for st in goal):
            continue
        if road is not None and road.contains(Point(*problem.initial_state.position)):
            if not any(s.intersects(road) for st in goal for s in _shapes(st.position)):
                return (
                    f"the goal region of planning problem {pid} lies wholly off the lanelets, its car starts on "
                    "them: the way there crosses the road's boundary (the checker's road boundary test)"
                )
    return ""


def _road_area(cr: Any) -> Any:
    """The union of the lanelets' polygons (each made valid first: a self-touching lanelet makes
    GEOS's union raise), or None where GEOS cannot form it."""
    from shapely import GEOSException, make_valid, union_all

    try:
        return union_all([make_valid(lanelet.polygon.shapely_object) for lanelet in cr.lanelet_network.lanelets])
    except GEOSException as exc:
        LOG.info("the road's area not formed (%s): the goal's place on it not judged", exc)
        return None


def _shapes(position: Any) -> list[Any]:
    """The shapely shapes of a goal state's position (a shape, or a shape group)."""
    return [s.shapely_object for s in getattr(position, "shapes", [position])]


def valid_solution(cr: Any, problems: Any, solution: Any, feasibility: Feasibility) -> tuple[bool, dict[int, Any]]:
    """``commonroad_dc``'s ``valid_solution``: its tests called as it calls them (each may raise
    ``SolutionCheckerException`` as there), its feasibility test the one ``feasibility`` runs over
    the cores (started before, so that the caller can work meanwhile; the caller ends it)."""
    valid = checks_but_feasibility(cr, problems, solution)
    results = feasibility.results()
    return valid and all(result[0] for result in results.values()), results


def checks_but_feasibility(cr: Any, problems: Any, solution: Any) -> bool:
    """``valid_solution``'s tests before its feasibility test, as it calls them (each may raise)."""
    from commonroad_dc.feasibility import solution_checker as checker

    return all([
        checker.solved_all_problems(problems, solution),
        checker.goal_reached(cr, problems, solution),
        checker.starts_at_correct_state(solution, problems),
        not checker.obstacle_collision(cr, problems, solution),
        not checker.boundary_collision(cr, problems, solution),
        not checker.ego_collision(cr, problems, solution),
    ])  # fmt: skip


class Feasibility:
    """``commonroad_dc``'s ``solution_feasible`` (planning problem id -> (feasible, the inputs it
    reconstructed, the trajectory)), each state trajectory's steps tested in pieces on ``processes``
    cores by its ``trajectory_feasibility`` (see the module doc), started at once; the checker's own
    where a piece raises, or the solution is of inputs."""

    def __init__(self, solution: Any, dt: float, problems: Any, processes: int) -> None:
        from commonroad.common.solution import TrajectoryType

        self.solution, self.dt, self.problems = solution, dt, problems
        self.solutions = solution.planning_problem_solutions
        inputs = any(s.trajectory_type in (TrajectoryType.Input, TrajectoryType.PMInput) for s in self.solutions)
        self.jobs: list[tuple[int, list[Any]]] = []  # (solution's index, its piece's states)
        for i, pp in enumerate([] if inputs else self.solutions):
            states = pp.trajectory.state_list  # a piece shares its first state with the last one's end
            n_pieces = max(1, min(PIECES_PER_PROCESS * processes if processes > 1 else 1, len(states) - 1))
            bounds = [round(j * (len(states) - 1) / n_pieces) for j in range(n_pieces + 1)]
            self.jobs += [(i, states[a : b + 1]) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
        self.pieces = ForkedMap(self._test, self.jobs, processes) if self.jobs else None

    def _test(self, pieces: list[tuple[int, list[Any]]]) -> list[tuple[bool, list[Any]] | None]:
        from commonroad.scenario.trajectory import Trajectory
        from commonroad_dc.feasibility import feasibility_checker

        from avctl.report.checker_models import checker_dynamics

        out: list[tuple[bool, list[Any]] | None] = []
        failed: set[int] = set()  # the solutions a piece of this share failed: their later pieces cannot matter
        for i, states in pieces:
            pp = self.solutions[i]
            if i in failed:
                out.append(None)
                continue
            dynamics = checker_dynamics(pp.vehicle_model, pp.vehicle_type)
            try:
                ok, inputs = feasibility_checker.trajectory_feasibility(
                    Trajectory(states[0].time_step, states), dynamics, self.dt
                )
            except Exception:  # noqa: BLE001 - the checker's own test, run as it is, says how
                out.append(None)
                continue
            out.append((bool(ok), list(inputs.state_list)))
            if not ok:
                failed.add(i)
        return out

    def results(self) -> dict[int, Any]:
        from commonroad.scenario.trajectory import Trajectory
        from commonroad_dc.feasibility import solution_checker as checker

        if self.pieces is None:
            return checker.solution_feasible(self.solution, self.dt, self.problems)
        answers: list[tuple[bool, list[Any]] | None] = self.pieces.results()
        results = {}
        for i, pp in enumerate(self.solutions):
            inputs: list[Any] = []
            feasible = True
            for (j, _), answer in zip(self.jobs, answers, strict=True):
                if j != i or not feasible:
                    continue
                if answer is None:  # a piece raised (or was not tested): the checker's own test says how
                    return checker.solution_feasible(self.solution, self.dt, self.problems)
                feasible, piece = answer
                inputs += piece
            if not inputs:  # a trajectory of one state: no step to test, the checker's own says how
                return checker.solution_feasible(self.solution, self.dt, self.problems)
            results[pp.planning_problem_id] = (feasible, Trajectory(inputs[0].time_step, inputs), pp.trajectory)
        return results

    def cancel(self) -> None:
        if self.pieces is not None:
            self.pieces.cancel()
