"""Driving every planning problem of a CommonRoad file, one run each (:func:`avctl.api.solve`).

In the order of their ids (``scenario.planning_problem`` picks one): the cars of the runs before are
road users of the runs after (recorded: they do not give way), so that the egos do not collide
with each other. The file is parsed once for all of them.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from avctl.errors import ScenarioError
from avctl.settings.run import RunConfig
from avctl.sim.result import RunResult

EGO_OBSTACLE_ID = 900_000_000
"""Obstacle ids of the egos of a file's other planning problems (clear of the file's own)."""


def solve_file(file: str, cfg: RunConfig, controller: Any = None, deadline: float | None = None) -> list[RunResult]:
    """Each planning problem's run of ``file`` under ``cfg`` (see the module doc), each ending by
    ``deadline`` (:func:`avctl.sim.loop.simulate`)."""
    from avctl.report.commonroad_output import ego_obstacle
    from avctl.road.commonroad import planning_problem_ids, read_once
    from avctl.sim.loop import scenario_for, simulate

    with read_once():  # one parse of the file for all its planning problems
        pick = cfg.scenario.planning_problem
        ids = [pick] if pick is not None else planning_problem_ids(file)
        if not ids:
            raise ScenarioError(f"{file}: no planning problem in this file: nothing to drive")
        results: list[RunResult] = []
        egos: list[Any] = []
        for pid in ids:
            one = replace(cfg, scenario=replace(cfg.scenario, planning_problem=pid))
            result = simulate(scenario_for(file, one, tuple(egos)), one, controller, deadline=deadline)
            result.metrics["planning_problem_id"] = pid
            results.append(result)
            egos.append(ego_obstacle(result, EGO_OBSTACLE_ID + len(egos)))
    return results
