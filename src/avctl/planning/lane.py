"""``--planner lane``: the route's centre line, at the controller's own speed (the paper's setup).

The plan is made once: the path is the scenario's reference path, and the coordinated controller
sets the speed along it as it always has (the speed planner of eq. 12, the following policy, the
goal's timing, the stop before the end of the mapped road). Its trajectory is the path ahead of the
car at the reference speed where it starts, for pictures. It is the default for the built-in
scenarios and scenario TOML files, so that the paper's runs and the robustness suite do not move.
"""

from __future__ import annotations

import numpy as np

from avctl.planning.interfaces import Observation, Plan
from avctl.road.scenario import Scenario


class LanePlanner:
    """The route's path (see the module doc)."""

    name = "lane"

    def __init__(self, scenario: Scenario, horizon_s: float = 5.0, step_s: float = 0.1) -> None:
        self.scenario, self.horizon_s, self.step_s = scenario, horizon_s, step_s
        self.reset()

    def reset(self) -> None:
        self._plan: Plan | None = None

    def plan(self, obs: Observation) -> Plan:
        if self._plan is None:
            self._plan = route_plan(self.scenario, obs, self.horizon_s, self.step_s)
        return self._plan


def route_plan(scenario: Scenario, obs: Observation, horizon_s: float, step_s: float) -> Plan:
    """The route's path as a plan that leaves the speed to the controller (``timed`` off)."""
    path = scenario.path
    m = obs.meas
    s0 = path.project(m.x_m, m.y_m).s_m
    v = max(scenario.reference_speed(obs.t_s, s0), 0.0)
    t = obs.t_s + step_s * np.arange(round(horizon_s / step_s) + 1)
    s = s0 + v * (t - obs.t_s)
    x, y = path.position(s)
    return Plan(
        t, np.asarray(x), np.asarray(y), path.heading_at(s), np.full(t.size, v), np.zeros(t.size),
        path.curvature_at(s), path, timed=False, kind="follow the route's lane",
    )  # fmt: skip
