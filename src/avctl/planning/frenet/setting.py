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
from avctl.vehicle.params import GRAVITY_MPS2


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
    accel_max_mps2: float = math.inf
    """The largest acceleration it may have [m/s^2] (on a CommonRoad file, the declared car's share) ..."""
    accel_switch_mps: float = math.inf
    """... falling above this speed as ``accel_max v_switch / v`` [m/s] (the declared car's power,
    as CommonRoad's vehicle models bound it)."""
    drive_accel_mps2: tuple[float, ...] = ()
    """The largest acceleration its drive gives at 0, 1, 2, ... m/s [m/s^2] (the nominal car's
    motor through its gear, less drag and rolling resistance, a share kept for the speed
    controller's corrections; empty: no bound of its own)."""
    judged_outline_m: tuple[float, float, float] | None = None
    """The footprint the road's boundary is judged on (ahead of and behind the reference point, and
    to either side) [m]: on a CommonRoad file the declared car's rectangle, which its checker tests
    (None: the footprint above)."""

    def accel_bound_mps2(self, accel_max: float, speed: np.ndarray) -> np.ndarray:
        """The largest acceleration at ``speed`` [m/s^2]: ``accel_max``, and no more than the car's:
        its own bound falling above the switch, and what its drive gives."""
        speed = np.maximum(speed, 1e-3)
        bound = np.minimum(accel_max, self.accel_max_mps2 * np.minimum(1.0, self.accel_switch_mps / speed))
        if self.drive_accel_mps2:
            table = np.asarray(self.drive_accel_mps2)
            bound = np.minimum(bound, np.interp(speed, np.arange(table.size, dtype=float), table))
        return bound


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


@dataclass(frozen=True)
class Limits:
    """The limits one pass of a plan's candidates keeps to: the comfort caps of ``[planning]``, or,
    widened (:func:`widened_limits`), the car's own."""

    accel_max_mps2: float
    """The largest acceleration planned [m/s^2] (and no more than the car's:
    :meth:`CarModel.accel_bound_mps2`)."""
    throttle_jerk_max_mps3: float
    """The fastest a positive acceleration rises [m/s^3] (inf: as the throttle's lag lets it)."""
    jerk_max_mps3: float
    """The largest longitudinal jerk [m/s^3]."""
    lateral_accel_max_mps2: float
    """The largest lateral acceleration [m/s^2] ..."""
    grip_mps2: float
    """... and acceleration and lateral acceleration together (the friction circle) [m/s^2]."""
    steer_rate_share: float
    """The share of the car's steering rate the curvature's change may ask of it [-]."""
    headway_s: float
    """What is ahead is kept this far ahead in time, in the collision test [s]."""
    clearance_m: float
    """Every road user's footprint grows by this on each side, in the collision test [m]."""
    road: RoadSpeed
    """The road's speed caps at these limits."""
    widened: bool = False
    """These are the car's limits, not the comfort caps."""


def comfort_limits(settings: PlanningSettings, car: CarModel, road: RoadSpeed) -> Limits:
    """The comfort caps of ``[planning]``: its accelerations and jerks, the lateral acceleration
    and ``friction_share`` of the assumed friction, the steering-rate share, headway and clearance."""
    st = settings
    grip = st.friction_share * car.mu * GRAVITY_MPS2
    return Limits(st.accel_max_mps2, st.throttle_jerk_max_mps3, st.jerk_max_mps3,
                  min(st.lateral_accel_max_mps2, grip), grip, st.steer_rate_share, st.headway_s, st.clearance_m,
                  road)  # fmt: skip


WIDENED_JERK_MPS3 = 30.0
"""The longitudinal jerk a widened plan may have [m/s^3]: braking, and releasing the brake, as
fast as the brake's own lag follows (CommonRoad's vehicle models bound no jerk)."""


def widened_limits(settings: PlanningSettings, car: CarModel, road: RoadSpeed) -> Limits:
    """The car's own limits (``planning.widen``): its acceleration (the declared car's share, no more
    than its drive gives), a throttle that rises as fast as its lag lets it, ``widened_friction_share``
    of the assumed friction for the lateral acceleration and the friction circle, the whole of the
    steering rate, ``widened_headway_s`` and ``widened_clearance_m``, and the road's caps at them."""
    st = settings
    grip = st.widened_friction_share * car.mu * GRAVITY_MPS2
    accel = car.accel_max_mps2 if math.isfinite(car.accel_max_mps2) else max(car.drive_accel_mps2, default=math.inf)
    return Limits(max(accel, st.accel_max_mps2), math.inf, max(WIDENED_JERK_MPS3, st.jerk_max_mps3), grip, grip,
                  1.0, st.widened_headway_s, st.widened_clearance_m, road, widened=True)  # fmt: skip


class PlanSetting:
    """The fixed setting of a run's plans: the scenario's route and lanes, the planner's settings,
    the car, the road's caps (no faster than the car goes), the horizon's time grid, the following
    gap, where the car must stand before the end of the mapped road, and the goal's centre in the
    route's Frenet frame."""

    def __init__(self, scenario: Scenario, settings: PlanningSettings, car: CarModel, road: RoadSpeed,
                 follow_gap: tuple[float, float], ends_at_goal: bool, road_end_margin_m: float,
                 road_widened: RoadSpeed | None = None) -> None:  # fmt: skip
        top = car.speed_max_mps
        self.road = _no_faster(road, top)
        self.comfort = comfort_limits(settings, car, self.road)
        self.widened = widened_limits(settings, car, _no_faster(road_widened or road, top))
        self.scenario, self.settings, self.car = scenario, settings, car
        self.ends_at_goal = ends_at_goal
        self.path = scenario.path
        self.lanes = scenario.lanes or LaneMap.single(scenario.path.length_m)
        self.road_area = scenario.road_area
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


def _no_faster(road: RoadSpeed, top: float) -> RoadSpeed:
    """The road's caps, no faster than ``top``, the car's top speed [m/s]."""
    return RoadSpeed(road.s_m, np.minimum(road.road_mps, top), np.minimum(road.limit_mps, top))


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
