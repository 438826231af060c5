"""The classical peers drive a straight line and a circle, within the same limits as the MPC."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.sim.loop import run

# Steady cross-track error on the 50 m circle at 50 km/h [m], with its reason:
# - the MPCs and the LQR (curvature feed-forward with the understeer term) converge to the path;
# - Stanley steers the front axle by the kinematic feed-forward atan(L kappa), which ignores the
#   understeer and the rear side slip, and settles inside the circle (measured +0.18 m);
# - pure pursuit aims the rear axle along a chord, which cuts nothing but the rear axle runs on
#   the circle only kinematically: with tyre slip the car settles outside (measured -0.15 m).
STEADY = {
    "e-mpc": (0.0, 0.01),
    "mpc": (0.0, 0.01),
    "lqr": (0.0, 0.01),
    "stanley": (0.18, 0.05),
    "pure-pursuit": (-0.15, 0.05),
}


@pytest.mark.parametrize("controller", list(STEADY))
def test_circle_steady_state_and_limits(controller):
    r = run("circle", controller)
    assert r.status == "ok"
    tr = r.trace
    last = tr[tr.t_s > tr.t_s.max() - 5.0]
    centre, tol = STEADY[controller]
    assert last.lateral_error_m.mean() == pytest.approx(centre, abs=tol)
    assert last.lateral_error_m.std() < 0.005  # settled
    assert np.all(np.abs(tr.steer_cmd_rad) <= tr.steer_bound_rad + 1e-9)
    step = np.abs(np.diff(tr.steer_cmd_rad))
    assert np.all(step <= 0.1 + 1e-9)  # the actuator's 1 rad/s at 10 Hz (MPC's du bound, matched)


@pytest.mark.parametrize("controller", list(STEADY))
def test_an_offset_start_is_brought_back_to_the_line(controller):
    """0.5 m left of a straight road at 36 km/h: every law first steers right, overshoots by less
    than half the offset (measured at most 0.19 m, the E-MPC), and holds the line after 10 s."""
    r = run("straight", controller, overrides=["scenario.speed_kph=36", "scenario.lateral_offset_m=0.5",
                                               "scenario.duration_s=15"])  # fmt: skip
    assert r.status == "ok"
    tr = r.trace
    assert tr.lateral_error_m.iloc[0] == pytest.approx(0.5)
    assert tr.steer_cmd_rad.iloc[1] < -0.05  # toward the line (negative: to the right)
    assert tr.lateral_error_m.min() > -0.25
    assert tr[tr.t_s > 10.0].lateral_error_m.abs().max() < 1e-3
    assert np.all(np.abs(tr.steer_cmd_rad) <= tr.steer_bound_rad + 1e-9)
