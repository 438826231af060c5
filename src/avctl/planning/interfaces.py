"""What a planner is to the loop: it sees an :class:`Observation` and returns a :class:`Plan`.

A planner of your own follows the `Planner` protocol (duck typing: no base class to inherit):
``reset()`` and ``plan(observation) -> Plan``, and an optional ``name``. avctl finds it as it finds
a controller (``--planner FILE.py:CLASS``, ``MODULE:CLASS`` or an entry point of the group
``avctl.planners``); a constructor that takes one argument gets the :class:`PlannerSetup`.

The loop re-plans every ``planning.replan_s``; the coordinated controller tracks the latest plan:
its lateral law previews the plan's path and curvature, its pedal logic follows the plan's speed in
time. Units are SI, angles in rad, times in run time (0 at the scenario's start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from avctl.road.path import Path
from avctl.vehicle.plant import Measurement

if TYPE_CHECKING:
    from avctl.planning.prediction import Prediction
    from avctl.road.scenario import Scenario
    from avctl.settings.run import RunConfig
    from avctl.vehicle.params import VehicleParams

__all__ = ["Observation", "Plan", "Planner", "PlannerSetup"]


@dataclass(frozen=True)
class Observation:
    """What a planner sees when it plans."""

    t_s: float
    """Run time [s]."""
    meas: Measurement
    """The car's measured state (with the sensors' noise, as the controller sees it)."""
    scenario: Scenario
    """The map and route (``scenario.path``, ``.lanes``, ``.speed_mps``, ``.speed_limit_mps``,
    ``.road_end_s``) and the goal (``scenario.goal``)."""
    road_users: Prediction
    """The other road users: where each is now, and where it is expected over the horizon."""
    previous: Plan | None = None
    """The plan the controller is tracking, if any."""


@dataclass(frozen=True, eq=False)
class Plan:
    """A time-stamped trajectory over a horizon, and the path the controller tracks along it."""

    t_s: np.ndarray
    """Run times of the trajectory's states [s] (evenly spaced, from the plan's time)."""
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    """Heading (continuous) [rad]."""
    v_mps: np.ndarray
    """Speed along the trajectory [m/s]."""
    a_mps2: np.ndarray
    """Acceleration along it [m/s^2]."""
    kappa_1pm: np.ndarray
    """Curvature [1/m], positive to the left."""
    path: Path
    """The geometry to track: from behind the car at the plan's time to beyond the horizon."""
    timed: bool = True
    """The controller follows the speed in time. False: the plan is a path only, and the
    controller's own speed policy (the speed planner, the following policy, the goal's timing)
    sets the speed along it (the ``lane`` planner)."""
    route_s_m: np.ndarray | None = None
    """The route's station at each of ``path``'s table stations (None: the path is the route's)."""
    kind: str = ""
    """What the plan does, in a few words ("keep lane", "change left", "stop", ...)."""
    note: str = ""
    """Why, when it is a fallback ("no collision-free candidate: braking", ...)."""
    candidates: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    """(x, y) of some of the candidates weighed, for pictures (a fan around the chosen one)."""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t0(self) -> float:
        """The plan's time [s]."""
        return float(self.t_s[0])

    def speed_at(self, t: float) -> float:
        """The planned speed at run time ``t`` [m/s] (held beyond the horizon)."""
        return _at(t, self.t_s, self.v_mps)

    def accel_at(self, t: float) -> float:
        """The planned acceleration at run time ``t`` [m/s^2] (0 beyond the horizon, held before)."""
        return _at(t, self.t_s, self.a_mps2) if t <= self.t_s[-1] else 0.0

    def route_station(self, s_plan: float) -> float:
        """The route's station [m] at station ``s_plan`` of the plan's path."""
        if self.route_s_m is None:
            return s_plan
        return float(np.interp(s_plan, self.path.s, self.route_s_m))

    def covers(self, t: float) -> bool:
        """Whether the plan can be driven at run time ``t``: within its horizon, or at any time for
        a path without timing."""
        return not self.timed or self.t_s[0] - 1e-9 <= t <= self.t_s[-1] + 1e-9


def _at(t: float, ts: np.ndarray, values: np.ndarray) -> float:
    """Linear interpolation on an evenly spaced time grid (held at the ends)."""
    n = ts.shape[0]
    if n == 1 or t <= ts[0]:
        return float(values[0])
    x = (t - ts[0]) / (ts[1] - ts[0])
    if x >= n - 1:
        return float(values[n - 1])
    k = math.floor(x)
    return float(values[k] + (x - k) * (values[k + 1] - values[k]))


@runtime_checkable
class Planner(Protocol):
    """A planner: a :class:`Plan` from an :class:`Observation`."""

    def reset(self) -> None:
        """Forget everything from an earlier run."""

    def plan(self, obs: Observation) -> Plan:
        """The plan from now on."""


@dataclass(frozen=True)
class PlannerSetup:
    """What a planner is built with (passed to a plugin's constructor when it takes one)."""

    scenario: Scenario
    """The scenario the run drives."""
    config: RunConfig
    """The run's resolved configuration (``config.planning``: the re-planning and the sampling
    planner's settings)."""
    car: VehicleParams
    """The nominal car (the controller's knowledge, not the plant's truth)."""
    sample_time_s: float
    """The controller's sample time [s]."""
