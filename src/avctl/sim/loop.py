"""The closed loop: the only place that knows plant, estimator, controller and logger.

Multi-rate: the controller runs every ``sim.sample_time_s``; between two of its steps the plant
integrates at its own fine step with the command and the environment held. A divergence of the
plant, or the car leaving the path or losing control beyond the configured bounds, ends the run
early with that status; the trace up to that point is kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import pandas as pd

from avctl.control.factory import build_controller, build_planner
from avctl.control.interfaces import Controller, StepInfo
from avctl.control.stability import kinematic_sideslip_rad
from avctl.errors import AvctlError, DivergenceError
from avctl.planning.prediction import IntentFutures, PresentFutures, RecordedFutures
from avctl.road.library import CarShape, load_scenario
from avctl.road.path import Projection
from avctl.road.scenario import Scenario
from avctl.road.traffic import Goal
from avctl.settings.run import RunConfig, declared_metrics, load_run_config, within_declared
from avctl.sim.goal_miss import goal_miss_reason
from avctl.sim.metrics import compute_metrics
from avctl.sim.replanning import Replanner, UnbuiltPlanner
from avctl.sim.result import RunResult
from avctl.traffic.sumo import SumoTraffic, open_traffic, with_simulated_traffic
from avctl.vehicle.commonroad import CommonRoadPlant
from avctl.vehicle.plant import Command, Measurement, Plant, PlantInterface


def _log_row(
    t: float,
    truth: Measurement,
    cmd: Command,
    info: StepInfo,
    proj: Projection,
    plant: PlantInterface,
    scenario: Scenario,
    env_mu: float,
    step_us: float,
) -> dict[str, float]:
    """One row of the trace: the true state, the command, the references, errors and diagnostics."""
    diag = plant.diagnostics()
    return {
        "t_s": t,
        "x_m": truth.x_m,
        "y_m": truth.y_m,
        "psi_rad": truth.psi_rad,
        "vx_mps": truth.vx_mps,
        "vy_mps": truth.vy_mps,
        "r_rad_s": truth.r_rad_s,
        "ax_mps2": truth.ax_mps2,
        "ay_mps2": truth.ay_mps2,
        "sideslip_rad": truth.sideslip_rad,
        "delta_rad": truth.delta_rad,
        "steer_cmd_rad": cmd.steer_rad,
        "throttle_cmd": cmd.throttle,
        "brake_cmd_mpa": cmd.brake_mpa,
        "throttle": diag["throttle"],
        "brake_mpa": diag["brake_mpa"],
        "pid_output": info.pid_output,
        "v_ref_mps": info.v_ref_mps,
        "v_ref_scenario_mps": info.v_ref_scenario_mps,
        "s_m": proj.s_m,
        "lateral_error_m": proj.lateral_error_m,
        "heading_error_rad": proj.heading_error_rad,
        "ctrl_lateral_error_m": info.lateral_error_m,
        "cf_hat_n_rad": info.cf_hat,
        "cr_hat_n_rad": info.cr_hat,
        "mu_hat": info.mu_hat,
        "cf_true_n_rad": diag["cf_true_n_rad"],
        "cr_true_n_rad": diag["cr_true_n_rad"],
        "steer_bound_rad": info.steer_bound_rad,
        "sideslip_bound_rad": info.sideslip_bound_rad,
        "qp_status": info.qp_status,
        "qp_fallback": info.qp_fallback,
        "slack": info.slack,
        "qp_iterations": info.qp_iterations,
        "disturbance_ay_mps2": info.disturbance_ay_mps2,
        "disturbance_yaw_rad_s2": info.disturbance_yaw_rad_s2,
        "mpc_step_us": info.step_time_us,
        "controller_step_us": step_us,
        "sensor_fault": info.sensor_fault,
        "lead_id": info.lead_id,
        "lead_gap_m": info.lead_gap_m,
        "lead_speed_mps": info.lead_speed_mps,
        "wind_speed_mps": scenario.wind.scale * float(scenario.wind.speed_mps(t)),
        "wind_from_rad": float(scenario.wind.from_rad(t)),
        "mu": env_mu,
        "motor_torque_nm": truth.motor_torque_nm,
        "battery_current_a": truth.battery_current_a,
        "battery_energy_wh": diag["battery_energy_j"] / 3600.0,
        "fy_front_n": truth.fy_front_n,
        "fy_rear_n": truth.fy_rear_n,
        "alpha_front_rad": truth.alpha_front_rad,
        "alpha_rear_rad": truth.alpha_rear_rad,
    }


NO_INFO = StepInfo(
    v_ref_mps=math.nan,
    v_ref_scenario_mps=math.nan,
    pid_output=math.nan,
    cf_hat=math.nan,
    cr_hat=math.nan,
    mu_hat=math.nan,
    steer_bound_rad=math.nan,
    sideslip_bound_rad=math.nan,
    lateral_error_m=math.nan,
)
"""The diagnostics of a controller that keeps none (a whole user controller without ``last``)."""

SIDESLIP_MIN_SPEED_MPS = 1.0
"""Below this speed the side slip does not judge loss of control [m/s]."""


FAULT_SPEED_MPS = 0.1
"""Below this speed toward what it touched, the car stood: it was run into [m/s]."""


def _failure(cfg: RunConfig, t: float, proj: Projection, truth: Measurement, fault_steps: int) -> tuple[str, str]:
    """The status that ends the run at this step, with its message, or ("", "") to go on."""
    ts = cfg.sim.sample_time_s
    car = cfg.vehicle
    # The side slip beyond what the road-wheel angle gives a car rolling without tyre slip (eq. 14):
    # a tight turn at walking pace has 20 deg of kinematic slip and is under control.
    kinematic = kinematic_sideslip_rad(truth.delta_rad, car.cg_to_front_axle_m, car.cg_to_rear_axle_m)
    # Below walking pace the side slip is ill-defined (v_y / v_x of two small numbers).
    moving = abs(truth.vx_mps) > SIDESLIP_MIN_SPEED_MPS
    beta_deg = math.degrees(truth.sideslip_rad - kinematic) if moving else 0.0
    # Counted in steps: 3 x 0.1 s is more than 0.3 s in floating point.
    if fault_steps > math.floor(cfg.sim.sensor_fault_max_s / ts + 1e-9):
        return "sensor-fault", f"non-finite measurements for {fault_steps * ts:.1f} s at t = {t:.2f} s"
    if abs(proj.lateral_error_m) > cfg.sim.off_path_m:
        return "off-path", f"cross-track error {proj.lateral_error_m:.2f} m at t = {t:.2f} s"
    if abs(beta_deg) > cfg.sim.lost_control_sideslip_deg or truth.vx_mps < cfg.sim.min_speed_mps:
        why = f"side slip {beta_deg:.1f} deg beyond the kinematic, speed {truth.vx_mps:.2f} m/s at t = {t:.2f} s"
        return "lost-control", why
    return "", ""


def _planner(scenario: Scenario, cfg: RunConfig, planner: Any) -> Any:
    """The run's planner (:func:`avctl.control.factory.build_planner`); one whose construction
    fails in its own code (not the user's settings) is contained like one whose plans fail."""
    try:
        return build_planner(scenario, cfg, planner)
    except AvctlError:
        raise
    except Exception as exc:  # noqa: BLE001 - a third-party or user planner's constructor: the run goes on
        name = planner if isinstance(planner, str) else (cfg.run.planner or "planner")
        return UnbuiltPlanner(str(name), exc)


def make_plant(cfg: RunConfig, rng: np.random.Generator) -> PlantInterface:
    """The plant the run asks for (``run.plant``)."""
    if cfg.run.plant == "avctl":
        return Plant(cfg.vehicle, cfg.plant, rng)
    model: Literal["mb", "std"] = "mb" if cfg.run.plant == "commonroad-mb" else "std"
    return CommonRoadPlant(cfg.vehicle, cfg.plant, rng, model, cfg.plant.commonroad_vehicle)


def _place(plant: PlantInterface, scenario: Scenario) -> None:
    """Put the car where and as the scenario starts it."""
    x0, y0, psi0 = scenario.initial_pose()
    start = scenario.start
    if start is None:
        plant.reset(x0, y0, psi0, scenario.v0)
    else:
        plant.reset(x0, y0, psi0, scenario.v0, 0.0, start.yaw_rate_rad_s, start.sideslip_rad)


def _collision(scenario: Scenario, cfg: RunConfig, t: float, truth: Measurement) -> tuple[str, str, dict]:
    """The ``collision`` status, its message and its facts, or ("", "", {})."""
    test = scenario.traffic.collision
    if test is None or not cfg.sim.judge_collisions:
        return "", "", {}
    car = cfg.vehicle
    # The footprint's centre: the CG moved to the middle between the front and rear ends.
    ahead = car.cg_to_front_axle_m + car.front_overhang_m - 0.5 * car.length_m
    c, s = math.cos(truth.psi_rad), math.sin(truth.psi_rad)
    hit = test(t, truth.x_m + ahead * c, truth.y_m + ahead * s, truth.psi_rad, car.length_m, car.width_m)
    if hit is None:
        return "", "", {}
    other = hit.state(t)
    lon = lat = 0.0
    if other is not None:
        dx, dy = other[0] - truth.x_m, other[1] - truth.y_m
        lon, lat = dx * c + dy * s, -dx * s + dy * c
    # The ego is at fault when it ran into something ahead of it (within 45 deg of its heading),
    # moving toward it; a standing car (braked, < 0.1 m/s toward it) is run into, not running.
    dist = math.hypot(lon, lat)
    toward = (truth.vx_mps * lon + truth.vy_mps * lat) / dist if dist > 0 else truth.vx_mps
    ahead_of_car = bool(lon > 0 and abs(lat) < lon)
    at_fault = ahead_of_car and toward > FAULT_SPEED_MPS
    # Where the other was: ahead, behind (within 45 deg of either), or at the side (crossing, merging).
    side = "ahead" if ahead_of_car else ("behind" if lon < 0 and abs(lat) < -lon else "side")
    facts = {"collision_time_s": t, "collision_obstacle_id": hit.id, "collision_obstacle_type": hit.kind,
             "ego_at_fault": at_fault, "collision_from": side}  # fmt: skip
    if at_fault:
        whose = " (ran into it from behind)"
    elif ahead_of_car:
        whose = " (the car stood; it was run into)"
    else:
        whose = f" (it was not ahead of the car: it came from {'behind' if side == 'behind' else 'the side'})"
    why = f"collision with {hit.kind} {hit.id} at t = {t:.2f} s" + whose
    return "collision", why, facts


ROAD_END_STANDING_M = 2.0
"""A car standing within this of its stop before the end of the mapped road has stopped there [m]."""


@dataclass
class Referee:
    """What ends a run, step by step: a failure (``_failure``), a collision, the goal, the end of
    the path or of the mapped road, standing still. It keeps what it needs across steps, and the
    facts the metrics report.

    The goal is judged on the scenario's own time steps, on the state the solution file holds
    there: the trace linearly interpolated between the two control steps around it (as
    :func:`avctl.report.commonroad_output.write_solution` resamples it). With ``sim.end_at_goal``
    the run ends at the first control step at or after the first goal step, and after one step
    of the scenario at least, so that the solution is a trajectory (CommonRoad's checker rejects
    a single state)."""

    scenario: Scenario
    cfg: RunConfig
    fault_steps: int = 0
    standing_s: float = 0.0
    goal_time: float = math.nan
    facts: dict[str, Any] = field(default_factory=dict)
    last: tuple[float, float, float, float, float] | None = None
    """The last control step's (t, x, y, psi, speed), for the goal steps between two of them."""

    def verdict(self, t: float, proj: Projection, truth: Measurement, info: StepInfo) -> tuple[str, str] | None:
        """(status, message) when the run ends at this step, else None."""
        self.fault_steps = self.fault_steps + 1 if info.sensor_fault else 0
        failed, why = _failure(self.cfg, t, proj, truth, self.fault_steps)
        if not failed:
            failed, why, self.facts = _collision(self.scenario, self.cfg, t, truth)
        if failed:
            return failed, why
        goal = self.scenario.goal
        if goal is not None:
            if math.isnan(self.goal_time):
                self._judge_goal(goal, t, truth)
            if self.cfg.sim.end_at_goal and t >= max(self.goal_time, goal.dt_s) - 1e-9:
                # At the next control step, and one scenario step on at least (a goal met at the
                # start): say when the run, and sim_time_s, ended.
                later = f", the run ended at t = {t:.2f} s" if t > self.goal_time + 1e-6 else ""
                return "ok", f"reached the goal at t = {self.goal_time:.2f} s{later}"
            if self.cfg.sim.end_at_goal and math.isnan(self.goal_time) and t > goal.time_s[1] + 1e-9:
                return "ok", f"the goal's time window closed at t = {goal.time_s[1]:.2f} s"
        end = self._road_end(t, proj, truth)
        if end is not None:
            return end
        if self.scenario.road_end_s is None and proj.s_m >= self.scenario.path.length_m - 0.05:
            return "ok", f"reached the end of the path at t = {t:.2f} s"
        ts = self.cfg.sim.sample_time_s
        still = abs(truth.vx_mps) < 0.05 and info.v_ref_mps < 0.05
        self.standing_s = self.standing_s + ts if still else 0.0
        if self.standing_s >= self.cfg.sim.standstill_end_s and not self._waiting(t):
            held = f"behind road user {info.lead_id}" if info.lead_id >= 0 else "where its reference stops"
            return "ok", f"stood still {held} for {self.standing_s:.0f} s at t = {t:.2f} s"
        return None

    def _judge_goal(self, goal: Goal, t: float, truth: Measurement) -> None:
        """Test the goal at the scenario's time steps since the last control step."""
        now = (t, truth.x_m, truth.y_m, truth.psi_rad, math.hypot(truth.vx_mps, truth.vy_mps))
        before, self.last = self.last, now
        for k in goal.steps_between(-1.0 if before is None else before[0], t):
            tk = goal.time_of(k)
            state: tuple[float, ...] = now[1:]
            if before is not None:  # np.interp between the two rows: the solution writer's own numbers
                pairs = zip(before[1:], now[1:], strict=True)
                state = tuple(float(np.interp(tk, (before[0], t), (a, b))) for a, b in pairs)
            if goal.reached(k, *state):
                self.goal_time = tk
                return

    def _road_end(self, t: float, proj: Projection, truth: Measurement) -> tuple[str, str] | None:
        """The end of the run once the car stands at its stop before the end of the mapped road
        (unless it waits there for a goal of time alone still ahead), or has driven past it: status
        ``road-end`` when it has a goal it has not reached, else ``ok``."""
        road_end = self.scenario.road_end_s
        if road_end is None:
            return None
        car = self.cfg.vehicle
        front = proj.s_m + car.cg_to_front_axle_m + car.front_overhang_m
        goal = self.scenario.goal
        status = "road-end" if goal is not None and math.isnan(self.goal_time) else "ok"
        if front > road_end:
            return status, f"drove past the end of the mapped road at t = {t:.2f} s"
        stop = road_end - self.cfg.sim.road_end_margin_m
        if abs(truth.vx_mps) < 0.05 and front > stop - ROAD_END_STANDING_M and not self._waiting(t):
            return status, f"stopped before the end of the mapped road at t = {t:.2f} s"
        return None

    def _waiting(self, t: float) -> bool:
        """Whether a standing car waits for its goal: one of time alone (to be on the road then)
        whose interval is still ahead."""
        goal = self.scenario.goal
        return goal is not None and not goal.has_position and math.isnan(self.goal_time) and t < goal.time_s[1]

    def goal_metrics(self, status: str, message: str, t_end: float) -> tuple[dict[str, Any], str]:
        """``goal_reached`` and ``time_to_goal_s`` where there is a goal, and the final message."""
        if self.scenario.goal is None:
            return {}, message or f"ran to the scenario's end at t = {t_end:.2f} s"
        reached = math.isfinite(self.goal_time)
        if not reached and status in ("ok", "road-end"):
            message = (message or f"the time limit at t = {t_end:.2f} s") + ", goal not reached"
        return {"goal_reached": reached, "time_to_goal_s": self.goal_time}, message


def simulate(scenario: Scenario, cfg: RunConfig, controller: Any = None, planner: Any = None,
             deadline: float | None = None) -> RunResult:  # fmt: skip
    """Run a controller on the plant through the scenario: ``controller`` (a name, a plugin spec,
    a law or controller class or object; see :func:`avctl.control.factory.build_controller`), or
    the configuration's ``run.controller``; ``planner`` likewise (see
    :func:`avctl.control.factory.build_planner`), or ``run.planner``.

    The planner plans every ``planning.replan_s`` (:class:`avctl.sim.replanning.Replanner`); a
    controller with ``follow(plan)`` tracks the latest plan, and the errors in the trace are
    against the path it tracks (``route_lateral_m``: the offset from the route's centre line).

    ``deadline`` (a ``time.monotonic()`` time): a run still going then ends with status
    ``timeout``, its trace kept (a batch's time limit per file)."""
    if scenario.source is not None:  # a CommonRoad file: within the limits of the car its solution names
        cfg = within_declared(cfg)
    ts = cfg.sim.sample_time_s
    car = cfg.vehicle
    front = car.cg_to_front_axle_m + car.front_overhang_m
    seed = cfg.traffic.seed if cfg.traffic.seed >= 0 else cfg.run.seed
    cosim, traffic_facts = open_traffic(scenario, cfg.traffic, seed, ts, (car.length_m, car.width_m, front))
    try:
        if cosim is not None:
            scenario = replace(scenario, traffic=cosim.traffic)  # live: read by controller, planner, judge
        result = _simulate(scenario, cfg, controller, planner, cosim, deadline)
    finally:
        if cosim is not None:
            cosim.close()
    result.metrics.update(traffic_facts)
    if scenario.source is not None:
        result.metrics.update(declared_metrics(cfg))
    if cosim is not None:
        result.metrics.update(cosim.metrics())
        result.extras["scenario"] = with_simulated_traffic(scenario, cosim)
    return result


def _simulate(
    scenario: Scenario, cfg: RunConfig, controller: Any, planner: Any, cosim: SumoTraffic | None,
    deadline: float | None = None,
) -> RunResult:  # fmt: skip
    """The loop of :func:`simulate`, with the road users recorded, or co-simulated by ``cosim``."""
    plant = make_plant(cfg, np.random.default_rng(cfg.run.seed))
    _place(plant, scenario)
    ctl: Controller = build_controller(scenario, cfg, controller)
    follow = getattr(ctl, "follow", None)
    ts = cfg.sim.sample_time_s
    # Recorded traffic is known in advance; traffic that reacts only as far as the present (and, for
    # ``traffic.prediction = "intent"``, what its recordings say its drivers meant to do).
    prediction: RecordedFutures | PresentFutures = RecordedFutures(scenario.traffic)
    if cosim is not None:
        prediction = PresentFutures(scenario.traffic, ts)
        if cfg.traffic.prediction == "intent" and not cfg.traffic.sumo_folder:  # a folder records no intent
            prediction = IntentFutures(scenario.traffic, cosim.recorded, ts)
    replanner = Replanner(
        _planner(scenario, cfg, planner), scenario, prediction,
        max(1, round(cfg.planning.replan_s / ts)), cfg.planning.budget_s, cfg.planning.horizon_s, cfg.planning.step_s,
    )  # fmt: skip
    referee = Referee(scenario, cfg)
    rows: list[dict[str, float]] = []
    status, message = "ok", ""
    s_true: float | None = None
    tracked, s_tracked = scenario.path, None
    # The wall clock starts after the first step, which loads (on a new machine, compiles) the
    # numba kernels: the real-time factor measures the run, not the compiler.
    wall0 = math.nan
    advanced = 0  # sample intervals the plant has integrated
    for k in range(max(1, math.ceil(scenario.duration_s / ts - 1e-9))):
        if k == 1:
            wall0 = time.perf_counter()
        t = k * ts
        meas = plant.measure()
        truth = plant.true_measurement()  # what the logs and metrics see, whatever the sensors say
        if isinstance(prediction, PresentFutures):
            prediction.ego = (truth.x_m, truth.y_m, truth.psi_rad)
        plan = replanner.at(k, t, meas)
        if plan is not None and follow is not None:
            follow(plan)
            if plan.path is not tracked:
                tracked, s_tracked = plan.path, None
        t0 = time.perf_counter()
        cmd = ctl.step(meas, t)
        step_us = (time.perf_counter() - t0) * 1e6
        info = getattr(ctl, "last", None) or NO_INFO
        # The truth's own projections (the controller's sees the noisy measurement): on the route
        # (its station: the road and air there) and on the path the controller tracks (the errors).
        route = scenario.path.project(truth.x_m, truth.y_m, truth.psi_rad, s_guess=s_true)
        s_true = route.s_m
        proj = route
        if tracked is not scenario.path:
            on = tracked.project(truth.x_m, truth.y_m, truth.psi_rad, s_guess=s_tracked)
            s_tracked = on.s_m
            proj = Projection(route.s_m, on.lateral_error_m, on.heading_error_rad)
        env = scenario.environment(t, route.s_m)
        row = _log_row(t, truth, cmd, info, proj, plant, scenario, env.mu, step_us)
        row["route_lateral_m"] = route.lateral_error_m
        row["plan_us"] = 1e3 * replanner.times_ms[-1] if plan is not None else math.nan
        rows.append(row)
        end = referee.verdict(t, proj, truth, info)
        if end is None and deadline is not None and time.monotonic() > deadline:
            end = "timeout", f"ran past its time limit at t = {t:.2f} s (the run's wall clock)"
        if end is not None:
            status, message = end
            break
        if cosim is not None:  # the road users on to the next step, having seen the car where it is
            cosim.step(k, truth.x_m, truth.y_m, truth.psi_rad, truth.vx_mps)
        try:
            plant.advance(cmd, env, ts)
        except DivergenceError as exc:
            status, message = "diverged", str(exc)
            break
        advanced += 1
    wall = time.perf_counter() - wall0 if math.isfinite(wall0) else math.nan
    trace = pd.DataFrame(rows)
    metrics = {**compute_metrics(trace, scenario, cfg.vehicle, ts), **referee.facts, **replanner.metrics()}
    metrics["sim_time_s"] = advanced * ts  # a run that ends at a step has not simulated past it
    goal, message = referee.goal_metrics(status, message, metrics["sim_time_s"])
    metrics.update(goal)
    if goal and not goal["goal_reached"]:
        metrics["goal_miss_reason"] = goal_miss_reason(
            scenario, cfg, status, replanner.records, replanner.failures, trace.t_s.to_numpy(), trace.s_m.to_numpy()
        )
    metrics["wall_time_s"] = wall
    timed_s = (advanced - 1) * ts  # the steps after the first
    metrics["real_time_factor"] = timed_s / wall if wall > 0 else float("nan")
    name = getattr(ctl, "name", None) or type(ctl).__name__
    return RunResult(
        scenario.name, name, status, trace, {"status": status, **metrics}, cfg.to_dict(), message,
        extras={"scenario": scenario, "plans": replanner.records},
    )  # fmt: skip


def run(
    scenario_name: str,
    controller: str | None = None,
    config_file: str | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
) -> RunResult:
    """Resolve the configuration, load the scenario and simulate (what ``avctl run`` does)."""
    cfg = load_run_config(config_file, overrides, scenario_name, controller, seed)
    return simulate(scenario_for(scenario_name, cfg), cfg)


def scenario_for(name_or_file: str, cfg: RunConfig, others: tuple[Any, ...] = ()) -> Scenario:
    """The scenario a configuration runs: the cone gates from the plant car's width, a CommonRoad
    route smoothed to the controller's car's turning radius (``others``: more road users of a
    CommonRoad file, see :func:`avctl.road.library.load_scenario`)."""
    car = cfg.nominal.vehicle
    turning_radius = car.wheelbase_m / math.tan(car.steer_max_rad)
    # Within the declared car's slow steering, the route's sharp turns are eased within the lanes;
    # tracked at the nominal car's own limits (the robustness suite), the lanes' centre line as mapped.
    ease = cfg.commonroad.keep_declared_limits
    return load_scenario(name_or_file, cfg.scenario, CarShape.of(cfg.vehicle), turning_radius, others, ease)
