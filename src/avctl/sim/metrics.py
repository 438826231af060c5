"""Run metrics, under the stable names of DESIGN.md (plus a few more).

Lateral error is the signed cross-track distance of the true CG to the path, heading error is
relative to the path tangent (for the paper's lane change, whose path runs along x, these are the
paper's y and psi errors). Means are over the controller's sample instants.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from avctl.road.scenario import Scenario
from avctl.vehicle.params import VehicleParams

CONE_RADIUS_M = 0.15
"""Base radius of a traffic cone [m]."""


def _mse(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.mean(x**2)) if x.size else float("nan")


def _max_abs(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else float("nan")


def cones_hit(trace: pd.DataFrame, cones: np.ndarray, car: VehicleParams, rate_hz: float = 200.0) -> int:
    """Number of cones the car's rectangular footprint touched at any time (trajectory resampled)."""
    t = trace["t_s"].to_numpy()
    if t.size < 2:
        return 0
    tf = np.arange(t[0], t[-1], 1.0 / rate_hz)
    x = np.interp(tf, t, trace["x_m"].to_numpy())
    y = np.interp(tf, t, trace["y_m"].to_numpy())
    psi = np.interp(tf, t, trace["psi_rad"].to_numpy())
    front = car.cg_to_front_axle_m + car.front_overhang_m
    rear = front - car.length_m
    half_w = car.width_m / 2
    hit = np.zeros(len(cones), dtype=bool)
    c, s = np.cos(psi), np.sin(psi)
    for i, (cx, cy) in enumerate(cones):
        dx, dy = cx - x, cy - y
        lon = dx * c + dy * s
        lat = -dx * s + dy * c
        inside = (lon > rear - CONE_RADIUS_M) & (lon < front + CONE_RADIUS_M) & (np.abs(lat) < half_w + CONE_RADIUS_M)
        hit[i] = bool(np.any(inside))
    return int(hit.sum())


PEDAL_DEADBAND = 0.02
"""Pedal commands below this share of their full travel do not count as a pedal in use [-]."""


def pedal_reversals(throttle: np.ndarray, brake_share: np.ndarray) -> int:
    """Changes from throttle to brake or back, ignoring commands below :data:`PEDAL_DEADBAND`
    (``brake_share``: brake command over its full pressure)."""
    pedal = np.where(throttle > PEDAL_DEADBAND, 1, np.where(brake_share > PEDAL_DEADBAND, -1, 0))
    used = pedal[pedal != 0]
    return int(np.count_nonzero(used[1:] != used[:-1]))


def longitudinal_metrics(trace: pd.DataFrame, car: VehicleParams, ts: float) -> dict[str, float]:
    """Ride and energy: jerk of the longitudinal specific force (what the passengers feel), pedal
    reversals, and the battery energy drawn net of regeneration (eq. 2, integrated by the plant)."""
    ax = trace["ax_mps2"].to_numpy()
    jerk = np.diff(ax) / ts if ax.size > 1 else np.zeros(1)
    jerk = jerk[np.isfinite(jerk)]
    energy = trace["battery_energy_wh"].to_numpy()
    energy_wh = float(energy[-1] - energy[0]) if energy.size else 0.0
    km = float(trace["s_m"].iloc[-1] - trace["s_m"].iloc[0]) / 1000.0 if len(trace) else 0.0
    return {
        "longitudinal_jerk_rms_mps3": float(np.sqrt(np.mean(jerk**2))) if jerk.size else 0.0,
        "longitudinal_jerk_max_mps3": float(np.max(np.abs(jerk))) if jerk.size else 0.0,
        "pedal_reversals": pedal_reversals(
            trace["throttle_cmd"].to_numpy(), trace["brake_cmd_mpa"].to_numpy() / car.brake_max_pressure_mpa
        ),
        "energy_wh": energy_wh,
        # Below 10 m travelled a per-km figure says nothing.
        "energy_wh_per_km": energy_wh / km if km > 0.01 else float("nan"),
    }


def following_metrics(trace: pd.DataFrame) -> dict[str, float]:
    """Car-following figures over the steps with a lead: the smallest bumper-to-bumper gap, time
    headway (gap over the car's speed, while moving) and time to collision (gap over the closing
    speed, while closing) [m, s]; NaN where there was no lead. Standard definitions, computed
    here from the logged lead (commonroad-crime's need its whole scenario object per step)."""
    gap = trace["lead_gap_m"].to_numpy()
    v = trace["vx_mps"].to_numpy()
    closing = v - trace["lead_speed_mps"].to_numpy()
    has = np.isfinite(gap)
    moving = has & (v > 0.5)
    approaching = has & (closing > 0.1)
    return {
        "min_gap_m": float(gap[has].min()) if has.any() else float("nan"),
        "min_time_headway_s": float((gap[moving] / v[moving]).min()) if moving.any() else float("nan"),
        "min_ttc_s": float((gap[approaching] / closing[approaching]).min()) if approaching.any() else float("nan"),
    }


SETTLE_S = 3.0
"""A run's tracking is judged after this time, or after its initial offset has halved [s]."""


def after_settle(t: np.ndarray, e: np.ndarray, settle_s: float = SETTLE_S) -> float:
    """Max |e| after ``settle_s`` or after the initial offset has halved, whichever is later [m];
    NaN for a run that ended before then (it has no settled part to judge), and the whole run's
    max when the offset never halved."""
    if e.size == 0:
        return math.nan
    e0 = abs(e[0])
    t_half = 0.0
    if e0 > 0.05:
        halved = np.flatnonzero(np.abs(e) <= 0.5 * e0)
        if not halved.size:
            return float(np.max(np.abs(e)))
        t_half = float(t[halved[0]])
    later = np.abs(e[t >= max(settle_s, t_half)])
    return float(later.max()) if later.size else math.nan


def compute_metrics(trace: pd.DataFrame, scenario: Scenario, car: VehicleParams, ts: float) -> dict[str, float]:
    """The metrics of one run from its trace."""
    m: dict[str, float] = {}
    e = trace["lateral_error_m"].to_numpy()
    m["lateral_mse_m2"] = _mse(e)
    m["lateral_rms_m"] = math.sqrt(m["lateral_mse_m2"]) if np.isfinite(m["lateral_mse_m2"]) else float("nan")
    m["lateral_max_abs_m"] = _max_abs(e)
    m["lateral_max_after_settle_m"] = after_settle(trace["t_s"].to_numpy(), e)
    m["heading_mse_rad2"] = _mse(trace["heading_error_rad"].to_numpy())
    m["speed_mse_mps2"] = _mse(trace["v_ref_mps"].to_numpy() - trace["vx_mps"].to_numpy())
    m["speed_mse_vs_scenario_mps2"] = _mse(trace["v_ref_scenario_mps"].to_numpy() - trace["vx_mps"].to_numpy())
    m["max_sideslip_deg"] = math.degrees(_max_abs(trace["sideslip_rad"].to_numpy()))
    ay = trace["ay_mps2"].to_numpy()
    m["max_lateral_accel_mps2"] = _max_abs(ay)
    m["max_lateral_jerk_mps3"] = _max_abs(np.diff(ay) / ts) if ay.size > 1 else 0.0
    m.update(longitudinal_metrics(trace, car, ts))
    delta = trace["delta_rad"].to_numpy()
    m["steer_rate_max_rad_s"] = _max_abs(np.diff(delta) / ts) if delta.size > 1 else 0.0
    steer_cmd = trace["steer_cmd_rad"].to_numpy()
    m["steer_cmd_rate_max_rad_s"] = _max_abs(np.diff(steer_cmd) / ts) if steer_cmd.size > 1 else 0.0
    solves = trace["qp_status"].to_numpy() != 0
    m["qp_solves"] = int(np.sum(solves))
    m["qp_failures"] = int(np.sum(trace["qp_fallback"].to_numpy()))
    # Timing from the second step on: the first loads (on a new machine, compiles) the kernels.
    later = np.arange(len(trace)) > 0
    step_us = trace["controller_step_us"].to_numpy()[later]
    mpc_us = trace.loc[solves & later, "mpc_step_us"].to_numpy()
    m["mpc_step_median_us"] = float(np.median(mpc_us)) if mpc_us.size else float("nan")
    m["mpc_step_p99_us"] = float(np.percentile(mpc_us, 99)) if mpc_us.size else float("nan")
    m["controller_step_mean_us"] = float(np.mean(step_us)) if step_us.size else float("nan")
    m["max_slack"] = float(np.nanmax(trace["slack"].to_numpy())) if np.isfinite(trace["slack"]).any() else 0.0
    m["sensor_faults"] = int(trace["sensor_fault"].sum()) if "sensor_fault" in trace else 0
    m["distance_m"] = float(trace["s_m"].iloc[-1]) if len(trace) else 0.0
    if scenario.cones is not None:
        m["cones_hit"] = cones_hit(trace, scenario.cones, car)
    if scenario.speed_limit_mps is not None and len(trace):
        # Above the posted limit (a goal that asks for more: planning.goal_over_speed_limit) [m/s].
        over = trace["vx_mps"].to_numpy() - scenario.speed_limit_mps(trace["s_m"].to_numpy())
        m["speed_limit_excess_mps"] = float(max(np.max(over), 0.0))
    if len(scenario.traffic):
        m.update(following_metrics(trace))
    tight = scenario.path.tighter_than(car.wheelbase_m / math.tan(car.steer_max_rad))
    m["path_tighter_than_car_m"] = float(sum(b - a for a, b, _ in tight))
    ref = scenario.reference
    if ref is not None and "Y_ref_m" in ref:
        # The paper's own measure for the general trajectory: global Y at equal time.
        y_ref = np.interp(trace["t_s"], ref["t_s"], ref["Y_ref_m"])
        m["global_y_mse_m2"] = _mse(trace["y_m"].to_numpy() - y_ref)
        m["global_y_max_abs_m"] = _max_abs(trace["y_m"].to_numpy() - y_ref)
    return m
