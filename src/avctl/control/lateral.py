"""The lateral part of the coordinated controller: the steering limits every law obeys (built from
the MPC's settings), and the LPV-MPC as a :class:`~avctl.control.interfaces.LateralLaw`.

The limits are the MPC's: eq. 23's angle bound tightened by the side-slip bound of eq. 15
(:func:`avctl.control.stability.steering_bound_rad`), and the step per sample, capped by the
actuator's rate. The MPC enforces them inside its QP; any other law's answer is clipped to them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from avctl.control.disturbance import DisturbanceObserver
from avctl.control.interfaces import LateralContext
from avctl.control.joint_mpc import JointStep
from avctl.control.lpv_model import BicycleParams, rate_limited_lag
from avctl.control.mpc import LateralMPC, MPCSettings, MPCStep, rejoin_reference
from avctl.control.stability import SteeringLimits
from avctl.vehicle.params import VehicleParams


def steering_limits(settings: MPCSettings, car: VehicleParams, sample_time_s: float) -> SteeringLimits:
    """The limits of the MPC's settings on the nominal car; with ``match_actuator`` the step is
    capped by the actuator's rate."""
    step = settings.steer_step_max_rad
    if settings.match_actuator:
        step = min(step, car.steer_rate_max_rad_s * sample_time_s)
    return SteeringLimits(
        car.cg_to_front_axle_m, car.cg_to_rear_axle_m, settings.steer_max_rad, car.steer_max_rad,
        settings.sideslip_steer_bound, settings.sideslip_free_lateral_accel_mps2, step,
    )  # fmt: skip


def mpc_settings_for(settings: MPCSettings, cost: str, car: VehicleParams, sample_time_s: float) -> MPCSettings:
    """The MPC's settings for a cost (``"standard"``, eq. 20, or ``"enhanced"``, eq. 25), matched to
    the nominal car's steering actuator when ``match_actuator`` is on: the lag its model carries
    (``steering_lag_model``) and the step its rate allows."""
    settings = dataclasses.replace(settings, cost=cost)  # type: ignore[arg-type]
    if not settings.match_actuator:
        return settings
    limits = steering_limits(settings, car, sample_time_s)
    kind = "exact" if settings.steering_lag_model in ("auto", "exact") else settings.steering_lag_model
    lag = car.steer_time_constant_s
    if kind != "exact":
        lag = rate_limited_lag(lag, car.steer_rate_max_rad_s, limits.step_max_rad, sample_time_s)
    return dataclasses.replace(settings, steering_lag_s=lag, steer_step_max_rad=limits.step_max_rad)


class MPCSteering:
    """The LPV-MPC (eq. 17-25) as a steering law: the Frenet state ``[v_y, e_psi, r, e_y]`` (and the
    measured road-wheel angle when the model carries the steering lag), the path's yaw rate over
    the horizon, the stiffnesses of the RLS and the planning friction for the yaw-rate bound."""

    enforces_limits = True
    """The QP holds the steering limits itself: the coordinator does not clip its answer again."""

    def __init__(self, settings: MPCSettings, car: VehicleParams, sample_time_s: float) -> None:
        self.mpc = LateralMPC(bicycle_of(car), settings)
        self.name = "e-mpc" if settings.cost == "enhanced" else "mpc"
        self.ts = sample_time_s
        tau = settings.disturbance_time_constant_s
        self.observer = DisturbanceObserver(tau, sample_time_s) if tau > 0 else None
        self._info: dict[str, float] = {}

    def reset(self) -> None:
        self.mpc.reset()
        if self.observer is not None:
            self.observer.reset()
        self._info = {}

    def steer(self, ctx: LateralContext) -> float:
        s = self.mpc.settings
        m = ctx.meas
        vx, kappa, x, y_ref = frenet_inputs(ctx, s, self.ts)
        r_ref = vx * kappa
        d = None if self.observer is None else self.observer.update(x, ctx.steer_prev_rad, m.vx_mps)
        out = self.mpc.step(x, ctx.steer_prev_rad, vx, ctx.cf, ctx.cr, r_ref, y_ref, ctx.mu, d)
        if self.observer is not None and out.disturbance_input is not None:
            self.observer.predicted(out.next_free, out.next_move, out.disturbance_input, ctx.steer_prev_rad)
        self._info = step_diagnostics(out, d)
        return out.steer_rad if math.isfinite(out.steer_rad) else ctx.steer_prev_rad

    def diagnostics(self) -> dict[str, float]:
        """The last step's QP status, fallback flag, slack, time [us], iterations and disturbance
        estimate."""
        return self._info


def bicycle_of(car: VehicleParams) -> BicycleParams:
    """What the LPV model needs of the nominal car."""
    return BicycleParams(
        car.mass_kg, car.yaw_inertia_kgm2, car.cg_to_front_axle_m, car.cg_to_rear_axle_m, car.steer_max_rad
    )


def frenet_inputs(
    ctx: LateralContext, s: MPCSettings, ts: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray | None]:
    """What the LPV-MPC (and the joint one) steer from: the scheduling speed [m/s], the path's
    curvature at the stations the car reaches at the middle of each sample interval (ZOH holds the
    path's yaw rate over it) [1/m], the Frenet state ``[v_y, e_psi, r, e_y]`` (and the measured
    road-wheel angle when the model carries the steering lag), and the rejoining reference."""
    m = ctx.meas
    vx = max(m.vx_mps, s.min_speed_mps)
    s_ahead = ctx.s_m + vx * ts * (np.arange(s.horizon) + 0.5)
    kappa = ctx.path.curvature_at(s_ahead)
    x = np.array([m.vy_mps, ctx.heading_error_rad, m.r_rad_s, ctx.lateral_error_m])
    if s.steering_lag_s > 0:
        x = np.append(x, m.delta_rad)
    e_rate = vx * math.sin(ctx.heading_error_rad) + m.vy_mps * math.cos(ctx.heading_error_rad)
    y_ref = rejoin_reference(ctx.lateral_error_m, e_rate, vx, ts, s.horizon, s.rejoin_lateral_accel_mps2)
    return vx, kappa, x, y_ref


def step_diagnostics(out: MPCStep | JointStep, d: np.ndarray | None) -> dict[str, float]:
    """A step's trace fields: QP status, fallback, slack, time [us], iterations, and the
    disturbance estimate when there is one."""
    info = {
        "qp_status": int(out.status),
        "qp_fallback": out.fallback,
        "slack": out.slack,
        "step_time_us": out.step_time_s * 1e6,
        "qp_iterations": out.iterations,
    }
    if d is not None:
        info["disturbance_ay_mps2"], info["disturbance_yaw_rad_s2"] = float(d[0]), float(d[1])
    return info
