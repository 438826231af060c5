"""The joint LPV-MPC as the coordinated controller's law of both axes (``--controller joint-mpc``).

The coordinator hands it what it hands the E-MPC (the Frenet state, the path, the stiffnesses, the
planning friction) and the speed reference over the horizon: the speed planner's, capped as the
PID's is, or a timed plan's with its station. It returns the steering and an acceleration command,
which the PID's own pedal logic turns into throttle and brake (:class:`~avctl.control.pid.AccelPedals`).
"""

from __future__ import annotations

import math

import numpy as np

from avctl.control.disturbance import DisturbanceObserver
from avctl.control.interfaces import LateralContext, LongitudinalContext
from avctl.control.joint_mpc import JointLimits, JointMPC, JointStep
from avctl.control.lateral import bicycle_of, frenet_inputs, step_diagnostics
from avctl.control.pid import lag_share
from avctl.settings.control import JointSettings, MPCSettings, PIDSettings
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams, axle_grip_share

SPEED_DISTURBANCE_MAX_MPS2 = 3.0
"""The bound of the missed acceleration's estimate [m/s^2]: a 10 % grade, or a gale head on."""
SPEED_DISTURBANCE_MIN_SPEED_MPS = 2.0
"""Below this the estimate decays (a standing car's speed says nothing of a missed push)."""


class JointDriving:
    """Steering and acceleration from one LPV-MPC (:class:`~avctl.control.joint_mpc.JointMPC`)."""

    enforces_limits = True
    """The QP holds the steering limits itself."""
    drives = True
    """It commands the acceleration too: the coordinator hands it the speed reference (:meth:`drive`)."""
    name = "joint-mpc"

    def __init__(
        self, mpc: MPCSettings, joint: JointSettings, pid: PIDSettings, car: VehicleParams, sample_time_s: float
    ) -> None:
        limits = JointLimits(
            pid.accel_max_mps2, pid.decel_max_mps2, joint.jerk_max_mps3,
            (car.throttle_time_constant_s, car.brake_time_constant_s), axle_grip_share(car),
            pid.jerk_max_mps3 if joint.pedal_rise_rows else 0.0,
        )  # fmt: skip
        self.mpc = JointMPC(bicycle_of(car), mpc, joint, limits)
        self.horizon = mpc.horizon
        self.ts = sample_time_s
        tau = mpc.disturbance_time_constant_s
        self.observer = DisturbanceObserver(tau, sample_time_s) if tau > 0 else None
        self._speed_gain = 1.0 - math.exp(-sample_time_s / joint.disturbance_time_constant_s)
        self.reset()

    def reset(self) -> None:
        self.mpc.reset()
        if self.observer is not None:
            self.observer.reset()
        self.accel_cmd = 0.0
        self.accel_model = 0.0
        """The model's acceleration state: the commands through its lag [m/s^2]."""
        self.d_accel = 0.0
        self._speed_predicted: float | None = None
        self._info: dict[str, float] = {}
        self.last_step: JointStep | None = None
        """The last step's outcome, its prediction over the horizon included."""

    def drive(
        self, ctx: LateralContext, lon: LongitudinalContext, v_ref: np.ndarray, station_error: float | None
    ) -> tuple[float, float]:
        """The road-wheel angle [rad] and the acceleration command [m/s^2] for one step;
        ``v_ref`` the reference speed at the end of each interval of the horizon."""
        s = self.mpc.settings
        m = ctx.meas
        vx, kappa, x, y_ref = frenet_inputs(ctx, s, self.ts)
        d = None if self.observer is None else self.observer.update(x, ctx.steer_prev_rad, m.vx_mps)
        self._update_speed_disturbance(m.vx_mps, self._grip_use(ctx.mu))
        out = self.mpc.step(
            x, (ctx.steer_prev_rad, self.accel_cmd), m.vx_mps, ctx.cf, ctx.cr, kappa, v_ref, lon.v_ref_mps,
            station_error, self.accel_model, y_ref, ctx.mu, d, self.d_accel,
        )  # fmt: skip
        self.last_step = out
        if self.observer is not None:
            self.observer.predicted(out.next_free, out.next_move[:, 0], out.disturbance_input, ctx.steer_prev_rad)
        steer = out.steer_rad if math.isfinite(out.steer_rad) else ctx.steer_prev_rad
        accel = out.accel_mps2 if math.isfinite(out.accel_mps2) else 0.0
        n_l = len(out.next_free) - 4
        moves = np.array([steer - ctx.steer_prev_rad, accel - self.accel_cmd])
        self._speed_predicted = vx + float(out.next_free[n_l + 1] + out.next_move[n_l + 1] @ moves)
        self.accel_model += (accel - self.accel_model) * lag_share(self.ts, self.mpc.accel_lag(self.accel_cmd))
        self.accel_cmd = accel
        self._info = {**step_diagnostics(out, d), "pid_output": accel}
        return steer, accel

    def _grip_use(self, mu: float) -> float:
        """The share of the friction ellipse the last step planned to use now (its first stage's
        accelerations, ``(s a_x)^2 + a_y^2`` against ``(margin mu g)^2``; 0 before the first)."""
        if self.last_step is None:
            return 0.0
        ax, ay = self.last_step.predicted[0, 3], self.last_step.predicted[0, 4]
        drive, brake = self.mpc.lon.grip_share
        grip = self.mpc.joint.friction_margin * mu * GRAVITY_MPS2
        return math.hypot((drive if ax >= 0.0 else brake) * ax, ay) / grip

    def _update_speed_disturbance(self, v: float, grip_use: float) -> None:
        """The missed acceleration from the last step's one-step speed prediction error; held while
        the tyres are near their grip (conditional integration): what the car then misses is the
        tyres' limit, and a command raised to make it up would take the grip the path needs."""
        if self._speed_predicted is None or v < SPEED_DISTURBANCE_MIN_SPEED_MPS or not math.isfinite(v):
            self.d_accel *= 1.0 - self._speed_gain
            return
        if grip_use > self.mpc.joint.disturbance_hold_grip_share:
            return
        miss = (v - self._speed_predicted) / self.ts  # d_a's drive of the speed is ts
        d = self.d_accel + self._speed_gain * miss
        self.d_accel = min(max(d, -SPEED_DISTURBANCE_MAX_MPS2), SPEED_DISTURBANCE_MAX_MPS2)

    def diagnostics(self) -> dict[str, float]:
        """The last step's QP status, fallback flag, slack, time [us], iterations, the acceleration
        command (as ``pid_output``) and the lateral disturbance estimate."""
        return self._info
