"""The coordinated controller (Fig. 3): speed planner -> PID -> pedals; RLS -> LPV-MPC -> steering.

One object behind the Controller protocol (``reset()``, ``step(measurement, t) -> Command``). It
projects the measured pose on the path (Frenet frame: cross-track and heading errors), asks the
planner for the speed there (eq. 12 with acceleration limits), runs the PID on the speed error,
updates the cornering-stiffness RLS (eq. 9-11), and hands the LPV-MPC the Frenet state, the path's
yaw rate over the horizon and the side-slip-tightened steering bound (eq. 15). The classical peers
take the MPC's place with the same limits. ``last`` holds the step's diagnostics for the log. A
non-finite pose is dead-reckoned from the motion sensors; without those the last command is held.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from avctl.control.baselines import LQRSteering, PurePursuit, Stanley
from avctl.control.estimation import FrictionEstimator, StiffnessRLS
from avctl.control.following import Follower
from avctl.control.lpv_model import BicycleParams, rate_limited_lag
from avctl.control.mpc import LateralMPC
from avctl.control.pid import SpeedPID
from avctl.control.pose_filter import PoseFilter
from avctl.control.speed_planner import SpeedPlanner, SteeringDemand
from avctl.control.stability import kinematic_sideslip_rad, understeer_gradient
from avctl.errors import ConfigError
from avctl.road.path import Path
from avctl.road.scenario import Scenario
from avctl.vehicle.plant import Command, Measurement
from avctl.vehicle.tire import nominal_cornering_stiffness


class Controller(Protocol):
    """What the loop drives the car with."""

    def reset(self) -> None: ...

    def step(self, measurement: Measurement, t: float) -> Command: ...


@dataclass(frozen=True)
class LateralContext:
    """What a steering law sees at one step."""

    meas: Measurement
    path: Path
    s_m: float
    lateral_error_m: float
    heading_error_rad: float
    cf: float
    cr: float


@dataclass
class StepInfo:
    """Diagnostics of one controller step (logged by the loop)."""

    s_m: float = 0.0
    lateral_error_m: float = 0.0
    heading_error_rad: float = 0.0
    v_ref_mps: float = 0.0
    v_ref_scenario_mps: float = 0.0
    pid_output: float = 0.0
    cf_hat: float = 0.0
    cr_hat: float = 0.0
    mu_hat: float = 0.0
    """The road friction the controller plans with (the estimate once clearly below the assumed
    one, else that) [-]."""
    steer_bound_rad: float = 0.0
    sideslip_bound_rad: float = 0.0
    """The side slip the steering bound allows (eq. 14 at the bound; eq. 13 where eq. 15 sets it)."""
    qp_status: int = 0
    qp_fallback: bool = False
    slack: float = float("nan")
    step_time_us: float = float("nan")
    qp_iterations: int = 0
    lead_id: int = -1
    """The road user followed (-1: none)."""
    lead_gap_m: float = float("nan")
    lead_speed_mps: float = float("nan")
    sensor_fault: bool = False
    """The measurement had non-finite values (the pose dead-reckoned, or the command held)."""


GOAL_CREEP_MPS = 1.0
"""Slowing to reach a goal on time never goes below this speed [m/s]."""
REPLAN_MU_CHANGE = 0.03
"""The planner re-plans when the friction estimate has moved by this share since its last plan."""


def nominal_planner(scenario: Scenario, cfg, mpc: LateralMPC) -> SpeedPlanner:  # type: ignore[no-untyped-def]
    """The speed planner on the controller's knowledge: the nominal car's steering (``mpc`` holds
    its steering bound), the assumed friction. The PID tuning plans with the same one."""
    car = cfg.nominal.vehicle
    lf, lr = car.cg_to_front_axle_m, car.cg_to_rear_axle_m
    steering = SteeringDemand(
        car.wheelbase_m,
        understeer_gradient(car.mass_kg, lf, lr, *nominal_cornering_stiffness(car)),
        mpc.steer_bound,
        car.steer_rate_max_rad_s,
    )
    return SpeedPlanner(scenario, cfg.planner, cfg.nominal.mu, steering)


class CoordinatedController:
    """Speed planner + PID + RLS + lateral law (LPV-MPC or a classical peer)."""

    def __init__(self, scenario: Scenario, cfg) -> None:  # type: ignore[no-untyped-def]  # RunConfig
        self.scenario, self.cfg = scenario, cfg
        # Designed on the nominal car and the assumed friction, never on the plant's truth.
        car, self.mu = cfg.nominal.vehicle, cfg.nominal.mu
        self.ts = cfg.sim.sample_time_s
        self.pid = SpeedPID(cfg.pid, self.ts, car)
        self.ff_preview_s = cfg.pid.preview_s(car)
        cf0, cr0 = nominal_cornering_stiffness(car)
        self.rls = StiffnessRLS(cf0, cr0, cfg.rls)
        self.friction = FrictionEstimator(self.mu, car, cfg.friction)
        self.pose_filter = PoseFilter.from_sensors(self.ts, cfg.plant)
        self.kind = cfg.run.controller
        self.lf, self.lr = car.cg_to_front_axle_m, car.cg_to_rear_axle_m
        # The MPC's limits apply to every lateral law (the step capped by the actuator's rate).
        self.steer_step_max = cfg.mpc.steer_step_max_rad
        if cfg.mpc.match_actuator:
            self.steer_step_max = min(self.steer_step_max, car.steer_rate_max_rad_s * self.ts)
        bicycle = BicycleParams(car.mass_kg, car.yaw_inertia_kgm2, self.lf, self.lr, car.steer_max_rad)
        mpc_settings = cfg.mpc
        if mpc_settings.match_actuator:
            mpc_settings = dataclasses.replace(
                mpc_settings,
                steering_lag_s=self._model_steering_lag(mpc_settings),
                steer_step_max_rad=self.steer_step_max,
            )
        # The MPC object also holds the one steering bound the peers obey.
        self.mpc = LateralMPC(bicycle, mpc_settings)
        self.law = None
        if self.kind not in ("e-mpc", "mpc"):
            self.law = {
                "pure-pursuit": lambda: PurePursuit(cfg.baseline, car.wheelbase_m, self.lr),
                "stanley": lambda: Stanley(cfg.baseline, car.wheelbase_m, self.lf),
                "lqr": lambda: LQRSteering(cfg.baseline, car.mass_kg, car.yaw_inertia_kgm2, self.lf, self.lr, self.ts),
            }[self.kind]()
        elif abs(cfg.mpc.sample_time_s - self.ts) > 1e-12:
            raise ConfigError("mpc.sample_time_s must equal sim.sample_time_s")
        self.planner = nominal_planner(scenario, cfg, self.mpc)
        front = car.cg_to_front_axle_m + car.front_overhang_m
        self.follower = Follower(cfg.follow, scenario.traffic, scenario.path, front, car.width_m)
        self.reset()

    def _model_steering_lag(self, mpc_settings) -> float:  # type: ignore[no-untyped-def]  # MPCSettings
        """The steering lag the MPC's model carries (``MPCSettings.steering_lag_model``) [s]."""
        car, kind = self.cfg.nominal.vehicle, mpc_settings.steering_lag_model
        if kind == "auto":
            kind = "exact"
        if kind == "exact":
            return car.steer_time_constant_s
        return rate_limited_lag(car.steer_time_constant_s, car.steer_rate_max_rad_s, self.steer_step_max, self.ts)

    def reset(self) -> None:
        self.pid.reset()
        self.rls.reset()
        self.friction.reset()
        self.follower.reset()
        if self.planner.mu != self.mu:
            self.planner.replan(self.mu)
        self.mpc.reset()
        self.s_guess: float | None = None
        self._v_ref_prev: float | None = None
        self.u_prev = 0.0
        self.last = StepInfo()
        self.last_command = Command()
        self.pose_filter.reset()

    def _usable(self, m: Measurement) -> tuple[Measurement | None, bool]:
        """The measurement to control with, its pose filtered (:mod:`avctl.control.pose_filter`), and
        whether it had a fault. A non-finite pose with good motion sensors is bridged by odometry;
        with bad motion sensors there is nothing to control with (None)."""
        pose, fault = self.pose_filter.update(m)
        if pose is None:
            return None, True
        if pose == (m.x_m, m.y_m, m.psi_rad):
            return m, fault
        return dataclasses.replace(m, x_m=pose[0], y_m=pose[1], psi_rad=pose[2]), fault

    def step(self, measurement: Measurement, t: float) -> Command:
        m, fault = self._usable(measurement)
        if m is None:
            # Not even the motion sensors: hold the last command (the loop ends the run if it lasts).
            self.last = dataclasses.replace(
                self.last, sensor_fault=True, step_time_us=float("nan"), qp_status=0, qp_fallback=False
            )
            return self.last_command
        path = self.scenario.path
        proj = path.project(m.x_m, m.y_m, m.psi_rad, s_guess=self.s_guess)
        self.s_guess = proj.s_m
        info = StepInfo(
            s_m=proj.s_m,
            lateral_error_m=proj.lateral_error_m,
            heading_error_rad=proj.heading_error_rad,
            sensor_fault=fault,
        )

        mu = self._estimate_friction(m)
        info.mu_hat = mu

        # Longitudinal: planned speed (eq. 12 + limits), goal timing, following -> PID (eq. 16).
        v_ref, a_ff = self._speed_reference(m, t, proj.s_m, info)
        # The map's grade, for slope compensation (an HD map carries it).
        grade = float(self.scenario.grade_rad(proj.s_m))
        u_pid, throttle, brake = self.pid.step(v_ref, m.vx_mps, a_ff, grade)
        info.v_ref_mps, info.pid_output = v_ref, u_pid
        info.v_ref_scenario_mps = self.scenario.reference_speed(t, proj.s_m)

        # Lateral: RLS (eq. 9-11) -> the steering law under the same limits.
        grip = tuple(self.friction.mu * fz for fz in self._axle_loads(m))
        cf, cr = self.rls.update(m.fy_front_n, m.fy_rear_n, m.alpha_front_rad, m.alpha_rear_rad, grip)
        info.cf_hat, info.cr_hat = cf, cr
        bound = self.mpc.steer_bound(m.vx_mps)
        info.steer_bound_rad = bound
        info.sideslip_bound_rad = kinematic_sideslip_rad(bound, self.lf, self.lr)
        if self.law is None:
            steer = self._mpc_steer(m, proj.s_m, proj.lateral_error_m, proj.heading_error_rad, cf, cr, info)
        else:
            ctx = LateralContext(m, path, proj.s_m, proj.lateral_error_m, proj.heading_error_rad, cf, cr)
            raw = self.law.steer(ctx)  # type: ignore[union-attr]
            step = float(np.clip(raw - self.u_prev, -self.steer_step_max, self.steer_step_max))
            steer = float(np.clip(self.u_prev + step, -bound, bound))
        self.u_prev = steer
        self.last = info
        self.last_command = Command(throttle=throttle, brake_mpa=brake, steer_rad=steer)
        return self.last_command

    def _speed_reference(self, m: Measurement, t: float, s: float, info: StepInfo) -> tuple[float, float]:
        """The speed the PID tracks [m/s] and its feed-forward acceleration [m/s^2]: the planner's
        speed, capped so that a goal on the path with a time window is not reached early (never a
        reason to go faster than planned), and by the following policy behind the road user ahead.
        The feed-forward is the planner's acceleration ``pid.feedforward_preview_s`` ahead (the
        pedal lag), or, when a cap governs, the cap's own rate of change."""
        v = max(m.vx_mps, 0.0)
        v_plan = v_ref = self.planner.speed(t, s)
        goal = self.scenario.goal
        if goal is not None and goal.s_m is not None and math.isfinite(goal.time_s[1]):
            t_mid = 0.5 * (goal.time_s[0] + goal.time_s[1])
            if t < t_mid and s < goal.s_m:
                on_time = max((goal.s_m - s) / max(t_mid - t, self.ts), GOAL_CREEP_MPS)
                v_ref = min(v_ref, on_time)
        lead = self.follower.lead(t, s)
        if lead is not None:
            v_follow = self.follower.speed(lead, m.vx_mps, self.ts)
            v_ref = min(v_ref, v_follow)
            info.lead_id, info.lead_gap_m, info.lead_speed_mps = lead.user.id, lead.gap_m, lead.speed_mps
        v_prev, self._v_ref_prev = self._v_ref_prev, v_ref
        if v_ref < v_plan:
            # A cap governs: its own rate of fall, from the last step (a cap that starts now is a
            # step, not a rate), no more than an emergency stop. A cap that rises (a creeping or
            # departing lead) gives no push: the feedback follows it.
            rate = (v_ref - v_prev) / self.ts if v_prev is not None and v_prev < v_plan else 0.0
            return v_ref, min(max(rate, -self.cfg.pid.emergency_decel_mps2), 0.0)
        ahead = self.ff_preview_s
        v_ahead = v_plan if ahead == 0.0 else self.planner.speed(t + ahead, s + v * ahead)
        v_after = self.planner.speed(t + ahead + self.ts, s + v * (ahead + self.ts))
        return v_ref, (v_after - v_ahead) / self.ts

    def _axle_loads(self, m: Measurement) -> tuple[float, float]:
        """Front and rear axle loads of the nominal car, with the longitudinal transfer [N]."""
        ax = m.ax_mps2 if math.isfinite(m.ax_mps2) else 0.0
        front, rear = self.friction.wheel_loads(ax, 0.0)
        return sum(front), sum(rear)

    def _estimate_friction(self, m: Measurement) -> float:
        """The friction estimate after this measurement; the planner re-plans when it moves by 3 %."""
        self.friction.update(m, (self.rls.cf, self.rls.cr), self.ts)
        mu = self.friction.mu_for_planning
        if abs(mu - self.planner.mu) > REPLAN_MU_CHANGE * self.planner.mu:
            self.planner.replan(mu)
        return mu

    def _mpc_steer(
        self, m: Measurement, s0: float, e_y: float, e_psi: float, cf: float, cr: float, info: StepInfo
    ) -> float:
        """The MPC step in the Frenet frame: state [v_y, e_psi, r, e_y], path yaw rate ahead."""
        n_p = self.cfg.mpc.horizon
        vx = max(m.vx_mps, self.cfg.mpc.min_speed_mps)
        # Stations the car reaches at the middle of each sample interval (ZOH holds r_ref over it).
        s_ahead = s0 + vx * self.ts * (np.arange(n_p) + 0.5)
        r_ref = vx * self.scenario.path.curvature_at(s_ahead)
        x = np.array([m.vy_mps, e_psi, m.r_rad_s, e_y])
        if self.mpc.settings.steering_lag_s > 0:
            x = np.append(x, m.delta_rad)
        out = self.mpc.step(x, self.u_prev, vx, cf, cr, r_ref, mu=self.friction.mu_for_planning)
        info.qp_status, info.qp_fallback = int(out.status), out.fallback
        info.slack, info.step_time_us, info.qp_iterations = out.slack, out.step_time_s * 1e6, out.iterations
        return out.steer_rad if math.isfinite(out.steer_rad) else self.u_prev
