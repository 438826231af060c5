"""The coordination (Fig. 3): estimation -> Frenet frame -> speed control and steering, limited.

At each step the :class:`~avctl.control.observer.Observer` filters the pose and updates the
friction and stiffness estimates; the pose is projected on the path (cross-track and heading
errors); the :class:`~avctl.control.longitudinal.SpeedControl` plans the speed and works the
pedals, re-planning when the friction estimate moves; the lateral law steers, and its answer is
held within the side-slip-tightened steering bound (eq. 15) and the actuator's rate; no throttle
while a driven axle slides (:class:`~avctl.control.stability.TractionCut`). When not even
the motion sensors are usable, the last command is held. The parts are built by
:func:`avctl.control.factory.build_controller`.

It tracks the latest plan (:meth:`CoordinatedController.follow`): its path is the one projected
on and previewed by the lateral law; a timed plan's speed in time is the one the pedals follow.
Until a plan arrives, and with the ``lane`` planner, the path is the scenario's.
"""

from __future__ import annotations

import dataclasses

from avctl.control.interfaces import LateralContext, LateralLaw, StepInfo
from avctl.control.longitudinal import SpeedControl
from avctl.control.observer import Observer
from avctl.control.stability import SteeringLimits, TractionCut, kinematic_sideslip_rad
from avctl.planning.interfaces import Plan
from avctl.road.path import Path
from avctl.vehicle.plant import Command, Measurement


def merge_diagnostics(info: StepInfo, part: object) -> None:
    """Copy a part's ``diagnostics()`` (StepInfo fields) into the step's record."""
    report = getattr(part, "diagnostics", None)
    if report is not None:
        for key, value in report().items():
            setattr(info, key, value)


class CoordinatedController:
    """Observer + speed control + a lateral law under the steering limits."""

    def __init__(
        self,
        path: Path,
        observer: Observer,
        longitudinal: SpeedControl,
        lateral: LateralLaw,
        limits: SteeringLimits,
        name: str,
        traction: TractionCut | None = None,
    ) -> None:
        """``traction``: the throttle's cut while a driven axle slides (None: none)."""
        self.path, self.observer, self.longitudinal, self.lateral = path, observer, longitudinal, lateral
        self.limits, self.name, self.traction = limits, name, traction
        self.ts = observer.ts
        self.lf, self.lr = limits.lf_m, limits.lr_m
        self.drives = bool(getattr(lateral, "drives", False))
        """The lateral law commands the acceleration too (the joint MPC): the pedal law is then
        the pedal logic it drives."""
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self.longitudinal.reset()
        self.lateral.reset()
        self.plan: Plan | None = None
        self.s_guess: float | None = None
        self.u_prev = 0.0
        self.last = StepInfo()
        self.last_command = Command()

    def follow(self, plan: Plan) -> None:
        """Track ``plan`` from now on: its path, and its speed in time when it is timed."""
        if plan is self.plan:
            return
        if plan.path is not self.path:
            self.path, self.s_guess = plan.path, None
        self.plan = plan
        self.longitudinal.follow(plan)

    def step(self, measurement: Measurement, t: float) -> Command:
        est = self.observer.update(measurement)
        if est is None:
            # Not even the motion sensors: hold the last command (the loop ends the run if it lasts).
            self.last = dataclasses.replace(
                self.last, sensor_fault=True, step_time_us=float("nan"), qp_status=0, qp_fallback=False
            )
            return self.last_command
        m = est.meas
        proj = self.path.project(m.x_m, m.y_m, m.psi_rad, s_guess=self.s_guess)
        self.s_guess = proj.s_m
        info = StepInfo(
            s_m=proj.s_m,
            lateral_error_m=proj.lateral_error_m,
            heading_error_rad=proj.heading_error_rad,
            sensor_fault=est.fault,
            mu_hat=est.mu,
            cf_hat=est.cf,
            cr_hat=est.cr,
        )
        self.longitudinal.plan_with(est.mu)
        s_route = proj.s_m if self.plan is None else self.plan.route_station(proj.s_m)
        if self.drives:
            lon = self.longitudinal.context(m, t, s_route, info)
        else:
            throttle, brake = self.longitudinal.step(m, t, s_route, info)
            merge_diagnostics(info, self.longitudinal.law)

        bound = self.limits.bound(m.vx_mps)
        info.steer_bound_rad = bound
        info.sideslip_bound_rad = kinematic_sideslip_rad(bound, self.lf, self.lr)
        ctx = LateralContext(
            m, self.path, proj.s_m, proj.lateral_error_m, proj.heading_error_rad, est.cf, est.cr,
            t, self.u_prev, bound, est.mu, self.ts,
        )  # fmt: skip
        if self.drives:
            # One law of both axes: the speed reference over its horizon in, the steering and an
            # acceleration command out, which the pedal logic turns into throttle and brake.
            speed = self.longitudinal
            v_ref = speed.horizon(t, s_route, lon.v_ref_mps, self.lateral.horizon)  # type: ignore[attr-defined]
            station_error = speed.station_error(t, proj.s_m)
            steer, accel = self.lateral.drive(ctx, lon, v_ref, station_error)  # type: ignore[attr-defined]
            throttle, brake = speed.law.pedals(dataclasses.replace(lon, a_ref_mps2=accel))
        else:
            raw = float(self.lateral.steer(ctx))
            if getattr(self.lateral, "enforces_limits", False):
                steer = raw
            else:
                steer = self.limits.apply(raw, self.u_prev, bound)
        merge_diagnostics(info, self.lateral)
        if throttle > 0.0 and self.traction is not None and self.traction.sliding(m, est.mu):
            throttle = 0.0
        self.u_prev = steer
        self.last = info
        self.last_command = Command(throttle=throttle, brake_mpa=brake, steer_rad=steer)
        return self.last_command
