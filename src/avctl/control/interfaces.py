"""What a controller is to the loop, and what the laws inside one receive and return.

Three ways to bring your own control law, each a `typing.Protocol` (duck typing: no base
class to inherit):

* a `LateralLaw` steers; avctl runs it inside its coordinated controller, with the speed
  planner and the PID on the pedals, the same steering limits as the MPC's, and the same
  estimators (``avctl run ... --controller file.py:Class``);
* a `LongitudinalLaw` works the pedals; the E-MPC steers;
* a `Controller` does everything: measurement in, command out.

Units are SI throughout; angles in rad, counter-clockwise positive; the lateral error is positive
with the car left of the path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from avctl.vehicle.plant import Command, Measurement

if TYPE_CHECKING:
    from avctl.road.path import Path

__all__ = [
    "Command",
    "Controller",
    "LateralContext",
    "LateralLaw",
    "LongitudinalContext",
    "LongitudinalLaw",
    "Measurement",
    "StepInfo",
]


@dataclass(frozen=True)
class LateralContext:
    """What a steering law sees at one controller step."""

    meas: Measurement
    """The measured state (pose already filtered; see `Measurement`)."""
    path: Path
    """The reference path: ``path.curvature_at(s)`` [1/m], ``path.heading_at(s)`` [rad], ..."""
    s_m: float
    """The car's station on the path (arc length of its projection) [m]."""
    lateral_error_m: float
    """Cross-track error, positive left of the path [m]."""
    heading_error_rad: float
    """The car's heading minus the path's [rad]."""
    cf: float
    """Front-axle cornering stiffness, as the RLS estimates it (eq. 9-11) [N/rad]."""
    cr: float
    """Rear-axle cornering stiffness, likewise [N/rad]."""
    t_s: float = 0.0
    """Simulation time [s]."""
    steer_prev_rad: float = 0.0
    """The road-wheel angle commanded at the last step [rad]."""
    steer_bound_rad: float = 0.0
    """The largest road-wheel angle allowed now (eq. 23, tightened by eq. 15) [rad]. The coordinator
    clips the law's answer to it and to the actuator's rate, whatever the law returns."""
    mu: float = 1.0
    """The road friction the controller plans with [-]."""
    sample_time_s: float = 0.1
    """The controller's sample time [s]."""


@dataclass(frozen=True)
class LongitudinalContext:
    """What a pedal law sees at one controller step."""

    meas: Measurement
    """The measured state."""
    t_s: float
    """Simulation time [s]."""
    v_ref_mps: float
    """The speed to track: the planner's, capped for the goal's time window and the road user ahead [m/s]."""
    a_ref_mps2: float
    """The reference's acceleration, a feed-forward (previewed by the pedal lag) [m/s^2]."""
    grade_rad: float = 0.0
    """The road's grade under the car, from the map (positive uphill) [rad]."""
    widened: bool = False
    """The plan followed is within the car's own limits, not the comfort caps (``planning.widen``):
    its acceleration is what the drive gives, its throttle as fast as the lag lets it rise."""


@runtime_checkable
class LateralLaw(Protocol):
    """A steering law: the road-wheel angle for one step.

    The factory builds it with the `ControllerSetup` when its
    constructor takes one argument (the nominal car, the sample time, the scenario), else with none.
    A ``name`` attribute, if any, labels the results (else the class's name). A ``diagnostics()``
    method, if any, returns `StepInfo` fields (e.g. ``{"qp_status": 1}``) for the trace.
    """

    def reset(self) -> None:
        """Forget everything from an earlier run."""

    def steer(self, ctx: LateralContext) -> float:
        """The road-wheel angle to command [rad]."""


@runtime_checkable
class LongitudinalLaw(Protocol):
    """A pedal law: throttle and brake for one step. Built like a `LateralLaw`."""

    def reset(self) -> None:
        """Forget everything from an earlier run."""

    def pedals(self, ctx: LongitudinalContext) -> tuple[float, float]:
        """The throttle [0-1] and the brake-line pressure [MPa] to command."""


@runtime_checkable
class Controller(Protocol):
    """What the loop drives the car with. A ``last`` attribute holding a `StepInfo`, if any,
    is logged each step; a ``name`` labels the results."""

    def reset(self) -> None:
        """Forget everything from an earlier run."""

    def step(self, measurement: Measurement, t: float) -> Command:
        """The command for the sample interval that starts at ``t`` [s]."""


@dataclass
class StepInfo:
    """Diagnostics of one controller step (logged by the loop; NaN where a controller has none)."""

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
    disturbance_ay_mps2: float = float("nan")
    """The MPC's estimate of the lateral acceleration its model misses (NaN without one) [m/s^2]."""
    disturbance_yaw_rad_s2: float = float("nan")
    """The same, of the yaw acceleration [rad/s^2]."""
    lead_id: int = -1
    """The road user followed (-1: none)."""
    lead_gap_m: float = float("nan")
    lead_speed_mps: float = float("nan")
    sensor_fault: bool = False
    """The measurement had non-finite values (the pose dead-reckoned, or the command held)."""
