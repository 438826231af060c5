"""The configuration of the planning layer (``[planning]``): how often the loop re-plans, a plan's
time budget, and the sampling planner's candidates, limits and costs (:mod:`avctl.planning.frenet`).
"""

from __future__ import annotations

from dataclasses import dataclass

from avctl.config import check_nonnegative, check_positive, check_range


@dataclass(frozen=True)
class PlanningSettings:
    """Re-planning and the sampling planner (Werling et al., ICRA 2010, in the route's Frenet frame)."""

    replan_s: float = 0.3
    """The loop re-plans this often [s] (three controller steps). Ours: fast enough that a car
    closing from behind or cutting in is seen within a third of a second, and that the plan the
    controller tracks never has more than 0.3 s of tracking error behind it; slower makes every
    plan start further from where the car is. What it costs: ``benchmarks/bench_planner.py``."""
    budget_s: float = 0.5
    """A plan's wall-clock budget [s]: a planner still working then is stopped (where the process
    can take a timer signal) or its late plan is dropped; the run goes on with the last plan, or
    brakes along it once it has run out, and says so (``plan_failures`` in the metrics)."""
    horizon_s: float = 5.0
    """How far ahead a plan reaches [s] (Werling's horizon: long enough to stop from 25 m/s at
    5 m/s^2, to see a car closing from behind, and to reach a goal window re-aimed each plan)."""
    step_s: float = 0.1
    """The time step of a plan's trajectory and of its collision test [s]."""
    lateral_times_s: tuple[float, ...] = (1.7, 2.5, 3.5, 5.0)
    """Durations of the lateral manoeuvres sampled (a lane change, a return, an offset) [s]; each
    is driven over the distance it takes at the current speed, at least ``lateral_min_m``."""
    lateral_min_m: float = 9.0
    """The shortest lateral manoeuvre, at a standstill and walking pace [m]."""
    lane_offsets_m: tuple[float, ...] = (-0.5, 0.0, 0.5)
    """Offsets from a lane's centre sampled in each lane [m] (room beside a parked car or a cyclist)."""
    longitudinal_times_s: tuple[float, ...] = (1.5, 2.5, 4.0, 5.5)
    """Durations of the longitudinal manoeuvres sampled (reaching a speed, a stop, a gap) [s]."""
    speed_fractions: tuple[float, ...] = (0.0, 0.4, 0.7, 0.9, 1.0, 1.1)
    """Speeds sampled for keeping a speed, as shares of the desired speed [-] (1.1: a little
    faster, to make up time for a goal window, within the road's limits)."""
    accel_max_mps2: float = 3.0
    """Largest acceleration a candidate may plan [m/s^2] (the pedal logic's ``pid.accel_max_mps2``:
    a car closing from behind may need the whole of it)."""
    decel_max_mps2: float = 8.0
    """Largest deceleration a candidate may plan [m/s^2] (below the pedal logic's 10: a margin for
    the brake lag; the cost weighs it); the braking fallback may use up to ``emergency_decel_mps2``."""
    emergency_decel_mps2: float = 9.0
    """Deceleration of the braking fallback when no candidate is free of collisions [m/s^2]."""
    jerk_max_mps3: float = 15.0
    """Largest longitudinal jerk a candidate may plan [m/s^3] (braking, and releasing the brake;
    comfort is the cost's business)."""
    throttle_jerk_max_mps3: float = 4.0
    """Largest rise of a positive acceleration a candidate may plan [m/s^3]: what the throttle's
    lag lets the car follow (the nominal car's 0.75 s to 3 m/s^2); a plan that asks for more is
    one the car lags behind (measured: from a standstill, 0.7 s behind its plan)."""
    lateral_accel_max_mps2: float = 6.0
    """Largest lateral acceleration a candidate may plan [m/s^2], and at most
    ``friction_share`` of the assumed friction's grip (``nominal.mu`` g)."""
    friction_share: float = 0.75
    """Share of the assumed friction's grip a candidate may use, acceleration and lateral
    acceleration together (the friction circle) [-]: the speed planner's reserve."""
    steer_rate_share: float = 0.8
    """Share of the nominal car's steering rate the curvature's rate of change may ask of it [-]."""
    steer_rate_window_s: float = 0.3
    """The curvature's rate of change is judged over this long [s]: its change over the window
    within the rate times the window (one step: the rate at every step). The controller previews
    the plan (the MPC's 0.9 s) and spreads a quintic's brief peak of curvature rate at its ends;
    measured, at the BMW 320i's 0.4 rad/s a step's window left no way past the parked car on
    ZAM_Tutorial_Urban (the car stood behind it), 0.3 s passed it steering at 0.38 rad/s."""
    clearance_m: float = 0.1
    """Every road user's footprint grows by this on each side in the collision test [m]: the
    tracking error (2-5 cm after settling). The car's own footprint is already the union of its
    outline and, on a CommonRoad file, the rectangle the checker collides for its solution's car.
    Measured: 0.25 left no collision-free candidate on DEU_Backnang, where the car must slip
    between a car crossing ahead and one closing from behind."""
    headway_s: float = 0.3
    """Whatever is ahead of the car is kept at least this far ahead in time (the footprint grows
    forward by the speed times this, over the first 2 s of a plan) [s]; the following target
    keeps ``follow.time_gap_s``. Measured: 0.6 s left no candidate on DEU_Backnang either."""
    pass_room_m: float = 5.0
    """Besides the standstill distance, a stop behind a standing road user is also sampled this
    much further back [m]: room to steer out and pass it (a car 2 m behind another cannot)."""
    road_margin_m: float = 0.15
    """The footprint's edge stays this far inside the drivable corridor [m]."""
    weight_lateral_jerk: float = 1.0
    """Cost of the lateral manoeuvre's jerk, ``int (d''')^2 ds`` [1/m^5]."""
    weight_offset: float = 2.0
    """Cost of the end offset from the route's lane centre, per m^2."""
    weight_lane_change: float = 4.0
    """Cost of ending in another lane than the route's."""
    weight_steer_rate: float = 22.0
    """Cost of the steering rate the candidate's curvature asks for, ``int (l dkappa/dt)^2 dt``
    [s/rad^2] (TR1's steering-rate term, at TR1's weight: the cost CommonRoad's competition ranks
    by)."""
    weight_lane_centre: float = 0.5
    """Cost of the offset from the nearest lane centre, ``int d^2 dt`` [1/(m^2 s)] (TR1's lane-centre
    term, at its weight)."""
    weight_obstacle_distance: float = 2.0
    """Cost of nearness to the road user ahead in the lane, ``int exp(-0.2 gap) dt`` [1/s] (TR1's
    distance term, at a quarter of its weight: at TR1's 8 the car slowed away from leads, and SM1's
    acceleration term rose 10 % over the reactive planner's)."""
    weight_oncoming_s: float = 5.0
    """Cost of each second the footprint spends over the line into an oncoming lane (passing on a
    two-way road; only where the line may be crossed). Measured: at 3 a second the car pulled out
    past a slow car 3 s before its goal's window on DEU_Flensburg (SUMO traffic) and was still over
    the line when it closed; at 10, with TR1's steering-rate and lane-centre terms, it waited
    behind a parked car for good rather than pass it."""
    weight_longitudinal_jerk: float = 0.05
    """Cost of the longitudinal jerk, ``int jerk^2 dt`` [s^5/m^2]."""
    weight_accel: float = 0.1
    """Cost of the acceleration, ``int a^2 dt`` [s^3/m^2] (comfort and energy; CommonRoad's SM1
    charges it most). Measured: at 0.5 SM1 fell where the car slows behind a lead (HRV_Pula, 3.6 to
    2.8 times the reactive planner's), but the car then followed at a 1.0 s time gap, not 1.6."""
    weight_speed: float = 1.0
    """Cost of the speed's departure from the desired speed, per (m/s)^2 (its mean over the horizon)."""
    weight_gap: float = 0.1
    """Cost of closing in on the road user ahead in the candidate's lane, ``int shortfall^2 dt``
    [1/(m^2 s)]: the shortfall of the gap from ``follow.standstill_m`` plus ``follow.time_gap_s``
    times the car's speed, weighed in over the first 2 s of a plan (the present gap is what it is).
    The collision test's headway is the hard minimum; this is the gap a driver keeps when nothing
    presses. Measured: without it the cheapest free candidate followed 0.2 s behind; at 0.3 and
    more it kept the gap in a jam on USA_US101 and missed the goal's window."""
    weight_standstill: float = 10.0
    """The same for the shortfall from ``follow.standstill_m`` alone [1/(m^2 s)]: the distance kept
    behind a standing road user (measured: 0.4 m behind a parked car with the time gap's weight alone)."""
    weight_goal_time: float = 20.0
    """Cost of arriving at the goal outside its time window, per s^2 (within the horizon; beyond
    it, the speed that arrives mid-window is the desired speed)."""
    weight_goal_offset: float = 10.0
    """Cost of passing the goal's station off the goal region's centre, per m^2 (a goal in a lane
    is reached in that lane)."""
    goal_over_speed_limit: bool = True
    """Where a goal's speed or time window cannot be met within a posted speed limit, the goal
    wins (up to the road's physical limits: curvature, steering, friction); the metrics report by
    how much the limit was exceeded (``speed_limit_excess_mps``). CommonRoad's checker judges the
    goal, not traffic rules. Off: the limit wins and the goal is missed."""
    widen: bool = True
    """Valid first: when no candidate within the comfort caps above is free of collision, or every
    free one misses the goal's time window, plan again within the car's own limits (the declared
    car's acceleration, no more than its drive gives, a throttle as fast as its lag, the whole of its
    steering rate, ``widened_friction_share``, ``widened_headway_s`` and ``widened_clearance_m``),
    with more candidates (launches along the road's caps, quicker lateral escapes, waits), before any
    fallback; said in the plan's log and counted (``plans_widened``). Measured on a corpus of 101
    files in recorded traffic that does not react: see ``benchmarks/bench_commonroad.py --corpus``."""
    widened_friction_share: float = 0.9
    """Share of the assumed friction's grip a widened plan may use, acceleration and lateral
    acceleration together [-] (the road's caps at it too)."""
    widened_headway_s: float = 0.0
    """The collision test's headway in a widened plan [s]: none (what is ahead only must not be touched)."""
    widened_clearance_m: float = 0.05
    """The collision test's clearance in a widened plan [m]: the tracking error after settling (2-5 cm)."""
    max_collision_checks: int = 3000
    """Candidates tested for collision per plan, cheapest first, at most (a deterministic budget:
    past it the plan brakes; about 3 us each)."""

    def __post_init__(self) -> None:
        check_positive(
            self, "replan_s", "budget_s", "horizon_s", "step_s", "lateral_min_m", "accel_max_mps2",
            "decel_max_mps2", "emergency_decel_mps2", "jerk_max_mps3", "throttle_jerk_max_mps3",
            "lateral_accel_max_mps2", "steer_rate_window_s",
            "max_collision_checks",
        )  # fmt: skip
        check_nonnegative(
            self, "clearance_m", "headway_s", "road_margin_m", "weight_lateral_jerk", "weight_offset",
            "weight_goal_offset",
            "weight_lane_change", "weight_longitudinal_jerk", "weight_accel", "weight_speed", "weight_goal_time",
            "weight_gap", "weight_standstill", "weight_oncoming_s", "weight_steer_rate", "weight_lane_centre",
            "weight_obstacle_distance",
        )  # fmt: skip
        check_range(self, "friction_share", 0.0, 1.0, lo_open=True)
        check_range(self, "widened_friction_share", 0.0, 1.0, lo_open=True)
        check_nonnegative(self, "widened_headway_s", "widened_clearance_m")
        check_range(self, "steer_rate_share", 0.0, 1.0, lo_open=True)
        check_range(self, "step_s", 0.01, 1.0)
        for name in ("lateral_times_s", "longitudinal_times_s", "speed_fractions"):
            values = getattr(self, name)
            if not values or any(not (v >= 0) for v in values):
                raise ValueError(f"{name} must be a non-empty list of numbers >= 0, got {list(values)}")
