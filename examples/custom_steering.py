"""Your own steering law, run by avctl in place of the MPC.

    avctl run paper-lane-change --controller examples/custom_steering.py:ProportionalSteering

avctl builds the class with the run's ControllerSetup (the nominal car, the sample time, the
scenario), calls ``steer(ctx)`` every step and clips the answer to the same steering bound and
rate as the MPC's. The speed planner and the PID keep the pedals.
"""

from __future__ import annotations

import math

from avctl import ControllerSetup, LateralContext


class ProportionalSteering:
    """delta = atan(L kappa) - k_psi e_psi - k_y e_y: proportional on the heading and the lateral
    error, with the path curvature's kinematic feed-forward (L the wheelbase)."""

    name = "proportional"

    def __init__(self, setup: ControllerSetup, k_lateral: float = 0.08, k_heading: float = 0.9) -> None:
        self.wheelbase_m = setup.car.wheelbase_m
        self.k_lateral = k_lateral  # [rad/m]
        self.k_heading = k_heading  # [rad/rad]

    def reset(self) -> None:
        """No state to forget."""

    def steer(self, ctx: LateralContext) -> float:
        kappa = float(ctx.path.curvature_at(ctx.s_m))
        return (
            math.atan(self.wheelbase_m * kappa)
            - self.k_heading * ctx.heading_error_rad
            - self.k_lateral * ctx.lateral_error_m
        )


if __name__ == "__main__":
    import avctl

    result = avctl.simulate("paper-lane-change", controller=ProportionalSteering)
    print(result.status, f"max cross-track {result.metrics['lateral_max_abs_m']:.3f} m")
