"""What every part of a plan reads: the car as the planner knows it (:class:`CarModel`), the road's
speed caps (:class:`RoadSpeed`), and the fixed setting of a run (:class:`PlanSetting`: the route,
its lanes, the goal, the horizon's time grid, the stop before the end of the mapped road).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from avctl.road.lanes import LaneMap
from avctl.road.scenario import Scenario
from avctl.settings.planning import PlanningSettings


@dataclass(frozen=True)
class CarModel:
    """What the planner knows of the car: its steering, its footprint, the friction it assumes."""

    wheelbase_m: float
    curvature_max_1pm: float
    """The tightest curvature it can steer (its lock) [1/m]."""
    curvature_rate_max_1pms: float
    """The fastest the curvature may change [1/(m s)] (the steering rate over the wheelbase)."""
    front_m: float
    """The footprint kept clear reaches this far ahead of the reference point [m]."""
    rear_m: float
    """... and this far behind it [m]."""
    half_width_m: float
    mu: float
    """The road friction it assumes [-]."""
    throttle_lag_s: float = 0.0
    """The throttle's first-order time constant [s]: how fast a positive acceleration can rise."""
    speed_max_mps: float = math.inf
    """Its top speed [m/s] (on a CommonRoad file, the declared car's share)."""
    accel_switch_mps: float = math.inf
    """Above this speed the largest acceleration falls as ``accel_max v_switch / v`` [m/s] (the
    declared car's power, as CommonRoad's vehicle models bound it)."""

    def accel_bound_mps2(self, accel_max: float, speed: np.ndarray) -> np.ndarray:
        """The largest acceleration at ``speed`` [m/s^2]: ``accel_max``, falling above the switch."""
        return accel_max * np.minimum(1.0, self.accel_switch_mps / np.maximum(speed, 1e-3))


@dataclass(frozen=True)
class RoadSpeed:
    """The speed planner's caps along the route."""

    s_m: np.ndarray
    road_mps: np.ndarray
    """The road's: curvature, steering and friction (eq. 12 and ours), braked into before a bend
    at the planner's deceleration, left at any acceleration the friction circle allows [m/s]."""
    limit_mps: np.ndarray
    """The scenario's reference under it, at the planner's accelerations: the cruising speed where
    the map posts no limit [m/s]."""


class PlanSetting:
    """The fixed setting of a run's plans: the scenario's route and lanes, the planner's settings,
    the car, the road's caps (no faster than the car goes), the horizon's time grid, the following
    gap, where the car must stand before the end of the mapped road, and the goal's centre in the
    route's Frenet frame."""

    def __init__(self, scenario: Scenario, settings: PlanningSettings, car: CarModel, road: RoadSpeed,
                 follow_gap: tuple[float, float], ends_at_goal: bool, road_end_margin_m: float) -> None:  # fmt: skip
        top = car.speed_max_mps
        self.road = RoadSpeed(road.s_m, np.minimum(road.road_mps, top), np.minimum(road.limit_mps, top))
        self.scenario, self.settings, self.car = scenario, settings, car
        self.ends_at_goal = ends_at_goal
        self.path = scenario.path
        self.lanes = scenario.lanes or LaneMap.single(scenario.path.length_m)
        self.oncoming_lines = oncoming_lines(self.lanes)
        self.standstill_m, self.time_gap_s = follow_gap
        self.n = int(round(settings.horizon_s / settings.step_s)) + 1
        self.t_rel = settings.step_s * np.arange(self.n)
        # The route's curvature slope, for the candidates' curvature.
        self.dkappa_ref = np.gradient(self.path.curvature, self.path.s)
        road_end = scenario.road_end_s
        self.stop_s = None if road_end is None else road_end - car.front_m - road_end_margin_m
        goal = scenario.goal
        self.goal_sd: tuple[float, float] | None = None  # the goal region's centre, in the Frenet frame
        if goal is not None and goal.centre_xy is not None and goal.s_m is not None:
            on = self.path.project(*goal.centre_xy)
            self.goal_sd = (on.s_m, on.lateral_error_m)


def oncoming_lines(lanes: LaneMap) -> tuple[np.ndarray, np.ndarray]:
    """The lines into an oncoming lane at each station of ``lanes``, left and right [m]: halfway
    between its centre and the centre of the lane before it (NaN where there is none)."""
    n = lanes.s_m.size
    left, right = np.full(n, np.nan), np.full(n, np.nan)
    if lanes.oncoming is None:
        return left, right
    c, own = lanes.centres_m, lanes.own
    for j in range(n):
        for line, rows in ((left, range(own + 1, c.shape[0])), (right, range(own - 1, -1, -1))):
            for r in rows:
                if lanes.oncoming[r, j]:
                    before = r - 1 if r > own else r + 1
                    line[j] = 0.5 * (c[r, j] + c[before, j])
                    break
    return left, right


HEADWAY_RAMP_S = 2.0
"""A candidate has this long to open the headway to a road user ahead [s] (the present gap is
what it is): the collision test's and the gap cost's."""
