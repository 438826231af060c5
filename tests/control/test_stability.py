"""The traction cut (:class:`avctl.control.stability.TractionCut`) and the tyre's peak slip it reads."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import avctl
from avctl.control.stability import TRACTION_CUT_MIN_SPEED_MPS, TractionCut
from avctl.vehicle.dynamics import kernel_params
from avctl.vehicle.params import load_vehicle
from avctl.vehicle.plant import Measurement
from avctl.vehicle.tire import combined_forces, lateral_peak_slip_rad


@pytest.mark.parametrize("mu", [1.0, 0.6, 0.4])
@pytest.mark.parametrize("load_share", [0.5, 1.0, 1.5])
def test_the_peak_slip_is_where_the_pure_side_force_peaks(mu, load_share):
    """The slip angle of the largest pure side force on a fine grid is the closed form's, at each
    load and friction; and it scales with mu (the stiffness does not change with it, the peak does)."""
    car = load_vehicle()
    p = kernel_params(car)
    fz = load_share * car.static_axle_loads_n[0] / 2
    alphas = np.linspace(1e-4, 0.5, 50001)
    forces = [combined_forces(0.0, a, fz, mu, p)[1] for a in alphas]
    peak = lateral_peak_slip_rad(fz, mu, p)
    assert alphas[int(np.argmax(forces))] == pytest.approx(peak, abs=2e-5)
    assert peak / lateral_peak_slip_rad(fz, 1.0, p) == pytest.approx(mu, rel=1e-12)


def _measured(v=15.0, front=0.0, rear=0.0):
    return Measurement(
        t=0.0, x_m=0.0, y_m=0.0, psi_rad=0.0, vx_mps=v, vy_mps=0.0, r_rad_s=0.0, ax_mps2=0.0, ay_mps2=0.0,
        delta_rad=0.0, fy_front_n=0.0, fy_rear_n=0.0, alpha_front_rad=front, alpha_rear_rad=rear,
        motor_torque_nm=0.0, battery_current_a=0.0,
    )  # fmt: skip


def test_the_cut_watches_the_driven_axles_past_their_peak():
    """A front-driven car's cut fires on its front slip past the peak at the estimated mu, either
    side, not on its rear's; a rear-driven car's the other way round; all-wheel drive on either;
    never below its speed or on a missing measurement."""
    front_driven = load_vehicle()
    assert front_driven.driven_axle == "front"
    cut = TractionCut.of(front_driven)
    peak = lateral_peak_slip_rad(0.5 * front_driven.static_axle_loads_n[0], 0.4, kernel_params(front_driven))
    assert cut.sliding(_measured(front=1.05 * peak), 0.4)
    assert cut.sliding(_measured(front=-1.05 * peak), 0.4)
    assert not cut.sliding(_measured(front=0.95 * peak), 0.4)
    assert not cut.sliding(_measured(front=1.05 * peak), 1.0)  # a dry road's tyre peaks 2.5x further
    assert not cut.sliding(_measured(rear=0.3), 0.4)
    assert not cut.sliding(_measured(v=0.9 * TRACTION_CUT_MIN_SPEED_MPS, front=0.3), 0.4)
    assert not cut.sliding(_measured(v=math.nan, front=0.3), 0.4)
    assert not cut.sliding(_measured(front=math.nan), 0.4)
    rear_driven = TractionCut.of(dataclasses.replace(front_driven, driven_axle="rear"))
    assert rear_driven.sliding(_measured(rear=0.3), 0.4) and not rear_driven.sliding(_measured(front=0.3), 0.4)
    all_wheels = TractionCut.of(dataclasses.replace(front_driven, driven_axle="all"))
    assert all_wheels.sliding(_measured(rear=0.3), 0.4) and all_wheels.sliding(_measured(front=0.3), 0.4)


def _throttle_while_sliding(result):
    """The steps whose throttle command is up while the driven front tyres slide (on the estimate)."""
    car = load_vehicle()
    t = result.trace
    fz, kernel = 0.5 * car.static_axle_loads_n[0], kernel_params(car)
    peak = np.array([lateral_peak_slip_rad(fz, mu, kernel) for mu in t.mu_hat])
    sliding = (t.vx_mps >= TRACTION_CUT_MIN_SPEED_MPS) & (t.alpha_front_rad.abs() > peak)
    return int(sliding.sum()), int((sliding & (t.throttle_cmd > 0.0)).sum())


@pytest.mark.parametrize("controller", ["e-mpc", "joint-mpc"])
def test_no_throttle_while_the_driven_tyres_slide_and_the_lane_change_on_ice_holds_closer(controller):
    """The paper's lane change on mu 0.4, untold: the first lane change is taken at the assumed
    friction and the front tyres slide. With the cut no step drives them then, and the joint MPC
    stays closer to the path (0.22 -> 0.12 m); without it the throttle is up in the slide (the
    joint MPC 9 of its 22 sliding steps, the E-MPC 1 of 6). The car's own traction control is off
    here: it keeps the driven wheels from spinning, and the E-MPC's front tyres then do not slide.
    The dry run never cuts."""
    wet = ["scenario.mu=0.4", "vehicle.traction_control=false"]
    on = avctl.simulate("paper-lane-change", controller=controller, overrides=wet)
    off = avctl.simulate("paper-lane-change", controller=controller, overrides=[*wet, "pid.traction_cut=false"])
    sliding, driven = _throttle_while_sliding(on)
    assert sliding > 5 and driven == 0
    assert _throttle_while_sliding(off)[1] > 0
    assert on.status == off.status == "ok"
    if controller == "joint-mpc":
        assert on.metrics["lateral_max_abs_m"] < 0.7 * off.metrics["lateral_max_abs_m"]
    dry = avctl.simulate("paper-lane-change", controller=controller)
    assert _throttle_while_sliding(dry)[0] == 0
