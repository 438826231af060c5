"""The estimation part of the coordinated controller: what it knows of the car and the road.

The pose filter (:mod:`avctl.control.pose_filter`) cleans the measured pose and bridges a sensor
gap by odometry; the friction estimate (:class:`~avctl.control.estimation.FrictionEstimator`)
and the cornering-stiffness RLS (eq. 9-11) follow the tyres' measured forces and slips.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from avctl.control.estimation import FrictionEstimator, StiffnessRLS
from avctl.control.pose_filter import PoseFilter
from avctl.vehicle.plant import Measurement


@dataclass(frozen=True)
class Estimate:
    """What the controller steers and brakes with at one step."""

    meas: Measurement
    """The measurement, its pose filtered."""
    fault: bool
    """The measurement had non-finite values."""
    cf: float
    """Front-axle cornering stiffness [N/rad]."""
    cr: float
    """Rear-axle cornering stiffness [N/rad]."""
    mu: float
    """The friction to plan with [-]."""


class Observer:
    """Pose filter, friction estimate and stiffness RLS, updated once a step."""

    def __init__(self, pose_filter: PoseFilter, rls: StiffnessRLS, friction: FrictionEstimator, ts: float) -> None:
        self.pose_filter, self.rls, self.friction, self.ts = pose_filter, rls, friction, ts

    def reset(self) -> None:
        self.pose_filter.reset()
        self.rls.reset()
        self.friction.reset()

    def update(self, measurement: Measurement) -> Estimate | None:
        """The estimate after this measurement; None when not even the motion sensors are usable
        (there is nothing to control with)."""
        pose, fault = self.pose_filter.update(measurement)
        if pose is None:
            return None
        m = measurement
        if pose != (m.x_m, m.y_m, m.psi_rad):
            m = dataclasses.replace(m, x_m=pose[0], y_m=pose[1], psi_rad=pose[2])
        # The friction first, on the stiffnesses of the last step; its grip bounds the RLS's.
        self.friction.update(m, (self.rls.cf, self.rls.cr), self.ts)
        front, rear = self._axle_loads(m)
        grip = (self.friction.mu * front, self.friction.mu * rear)
        cf, cr = self.rls.update(m.fy_front_n, m.fy_rear_n, m.alpha_front_rad, m.alpha_rear_rad, grip)
        return Estimate(m, fault, cf, cr, self.friction.mu_for_planning)

    def _axle_loads(self, m: Measurement) -> tuple[float, float]:
        """Front and rear axle loads of the nominal car at the mass its drive shows (the friction
        estimate's, :class:`~avctl.control.estimation.MassEstimate`), with the longitudinal
        transfer [N]."""
        ax = m.ax_mps2 if math.isfinite(m.ax_mps2) else 0.0
        front, rear = self.friction.wheel_loads(ax, 0.0)
        return sum(front), sum(rear)
