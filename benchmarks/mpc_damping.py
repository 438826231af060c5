"""The damping of the MPC's nominal closed loop over its operating range.

Without active constraints the MPC is a linear state feedback, du_0 = -k xi. Closing it around the
car's lateral model gives the closed-loop poles; the least damped of its lasting complex pairs
(|z| >= 0.5: the modes that do not halve within a step) says how oscillatory the loop is.
The grid: speed 1-40 m/s x cornering stiffness 0.5-1.5 x nominal (the RLS tracks it, so the
MPC's model has the same) x both costs x both steering models the MPC may carry
(the actuator's 0.05 s lag, and the rate-limited 0.1 s one of a saturating actuator), each closed
around the car it describes. The default settings otherwise (``--set key=value`` changes one of
``MPCSettings``). With the disturbance estimate on (``disturbance_time_constant_s``) its state is
part of the loop: the estimate, and the MPC's answer to it, close the loop around the car as they
run (:mod:`avctl.control.disturbance`). ``--paper`` shows the paper's cost (no terminal cost,
constant weights, eq. 25's decay on the increments, no disturbance estimate).
Last line: JSON with ``min_damping_ratio`` (the minimum over the grid; 1 where no pole is complex,
0 where the loop is unstable), ``max_spectral_radius`` (< 1: stable), the worst point of each cost
and model, ``mismatch_*``: the rate-limited model around the unsaturated actuator, and
``tyre_mismatch_spectral_radius``: the largest over speeds and both costs with the car's tyres
0.6-1.6 x the model's (what the disturbance estimate's time constant is chosen by).

The joint MPC (``joint-mpc``) likewise: its unconstrained first moves (steering and acceleration)
are a linear feedback on its state, closed around the joint model it describes (the steering's
exact lag, the powertrain's lag), with both disturbance estimates in the loop, over the same speeds
and stiffnesses, following a speed (the station error is then no state of the loop: it is zero at
every step) and a timed plan (its station error weighed). ``joint_min_damping`` is that grid's least
damping, ``joint_spectral_radius`` its largest pole.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from avctl.control.damping import (
    PAPER_SEDAN,
    PAPER_SEDAN_STIFFNESS,
    SPEEDS,
    STIFFNESS_SCALES,
    damping_of,
    loop_matrix,
    mismatch_radius,
    unconstrained,
)
from avctl.control.disturbance import DisturbanceObserver
from avctl.control.joint_mpc import JointLimits, JointMPC, joint_model
from avctl.control.lpv_model import LX
from avctl.control.mpc import LateralMPC, MPCSettings
from avctl.settings.control import JointSettings
from avctl.vehicle.params import load_vehicle

CAR = PAPER_SEDAN
CF, CR = PAPER_SEDAN_STIFFNESS
PLANT_LAG_S = 0.05
STEERING_MODELS = {"exact_lag": 0.05, "rate_limited_lag": 0.1}


PAPER_COST = {
    "terminal_cost": False,
    "heading_weight_speed_mps": 0.0,
    "q_yaw_rate": 0.0,
    "input_decay": True,
    "disturbance_time_constant_s": 0.0,
    "q_cross_track_rate": 0.0,
    "beta": 3.5,
}
OVERRIDES: dict[str, float] = {}
"""``--set`` values, over the defaults (and under ``--paper``)."""


def settings(cost: str, lag: float, paper: bool) -> MPCSettings:
    base = MPCSettings(**{**OVERRIDES, **(PAPER_COST if paper else {})})
    return unconstrained(base, cost=cost, steering_lag_s=lag)


def closed_loop(
    cost: str, model_lag: float, plant_lag: float, vx: float, scale: float, paper: bool
) -> tuple[float, float, float]:
    """(damping ratio of the dominant complex pair, its frequency [Hz], spectral radius); the damping
    is 0 when the loop is unstable."""
    mpc = LateralMPC(CAR, settings(cost, model_lag, paper))
    plant = LateralMPC(CAR, settings(cost, plant_lag, paper))
    ev = np.linalg.eigvals(loop_matrix(mpc, plant, vx, CF * scale, CR * scale))
    return damping_of(ev, mpc.settings.sample_time_s)


_SEDAN = load_vehicle("paper_sedan")
JOINT_LAGS = (_SEDAN.throttle_time_constant_s, _SEDAN.brake_time_constant_s)
"""The powertrain's and the brakes' lag the joint model schedules on (the paper sedan's)."""


def joint_loop_matrix(vx: float, scale: float, timed: bool, paper: bool) -> np.ndarray:
    """The joint MPC's closed loop on ``[xi (without e_s unless timed); d_lat; d_a]``, driving,
    around its own model at ``(vx, scale x the stiffnesses)`` on a straight road."""
    s = settings("enhanced", PLANT_LAG_S, paper)
    mpc = JointMPC(CAR, s, JointSettings(), JointLimits(1e3, 1e3, 1e4, JOINT_LAGS))
    cf, cr, n_c = CF * scale, CR * scale, s.control_horizon
    a, b, _, g, lon, n_l = joint_model(vx, cf, cr, mpc._car, s.sample_time_s, True, s.steering_lag_s, JOINT_LAGS[0])
    n = a.shape[0]
    e_s, dv = n_l, n_l + 1

    def first_moves(xi: np.ndarray, d: np.ndarray, d_a: float) -> np.ndarray:
        speed_error = xi[dv]  # the speed above the plan: the plan shifted down by it
        v_ref = np.full(s.horizon, vx - speed_error)
        station = xi[e_s] if timed else None
        qp = mpc.build_qp(xi[: n_l - 1], (xi[n_l - 1], xi[n - 1]), vx, cf, cr, np.zeros(s.horizon), v_ref,
                          vx - speed_error, station, xi[n_l + 2], None, 1.0, d, d_a)  # fmt: skip
        m = 2 * n_c
        z = -np.linalg.solve(qp["H"][:m, :m], qp["f"][:m])
        return np.array([z[0], z[n_c]])

    # The feedback, du_0 = -K [xi; d; d_a], by linearity (build_qp takes the lateral state, the last
    # inputs xi[n_l - 1] and xi[n - 1], the station error and the acceleration apart).
    m_state = n + 3
    zero = first_moves(np.zeros(n), np.zeros(2), 0.0)
    gain = np.zeros((2, m_state))
    for i in range(m_state):
        z = np.zeros(m_state)
        z[i] = 1e-3
        gain[:, i] = (first_moves(z[:n], z[n : n + 2], z[n + 2]) - zero) / 1e-3
    lat_gain = DisturbanceObserver(s.disturbance_time_constant_s, s.sample_time_s).gain
    lon_gain = DisturbanceObserver(JointSettings().disturbance_time_constant_s, s.sample_time_s).gain
    rows = [LX.VY, LX.R]
    state = np.hstack([np.eye(n), np.zeros((n, 3))])
    xi_next = a @ state + b @ gain  # the car is the model (the disturbance's push is the estimate's business)
    predicted = xi_next + g @ np.hstack([np.zeros((2, n)), np.eye(2), np.zeros((2, 1))])
    predicted[:, n + 2] += lon[:, 0]
    miss = xi_next - predicted
    d_next = np.hstack([np.zeros((2, n)), np.eye(2), np.zeros((2, 1))]) + lat_gain * np.linalg.solve(
        g[rows], miss[rows]
    )
    d_a_next = np.eye(1, m_state, n + 2) + lon_gain * miss[dv] / lon[dv, 0]
    loop = np.vstack([xi_next, d_next, d_a_next])
    keep = [i for i in range(m_state) if timed or i != e_s]
    return loop[np.ix_(keep, keep)]


def joint_damping(paper: bool) -> dict[str, object]:
    """The joint MPC's least damping and largest pole over speeds, stiffnesses, untimed and timed."""
    worst: tuple[float, dict | None] = (2.0, None)
    radius_max = 0.0
    for timed in (False, True):
        for vx in SPEEDS:
            for scale in STIFFNESS_SCALES:
                ev = np.linalg.eigvals(joint_loop_matrix(vx, scale, timed, paper))
                zeta, freq, radius = damping_of(ev, 0.1)
                radius_max = max(radius_max, radius)
                if zeta < worst[0]:
                    worst = (
                        zeta,
                        {"speed_mps": vx, "stiffness_scale": scale, "timed": timed, "freq_hz": round(freq, 3)},
                    )
    return {"joint_min_damping": round(worst[0], 4), "joint_worst_at": worst[1],
            "joint_spectral_radius": round(radius_max, 4)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--paper", action="store_true", help="the paper's cost: no terminal cost, constant weights")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an MPCSettings value")
    args = ap.parse_args()
    for item in args.set:
        key, _, value = item.removeprefix("mpc.").partition("=")
        OVERRIDES[key] = float(value)
    out: dict[str, object] = {"cost_settings": "paper" if args.paper else "default"}
    overall, radius_max = 1.0, 0.0
    cases = [(name, lag, lag) for name, lag in STEERING_MODELS.items()]
    cases.append(("mismatch", STEERING_MODELS["rate_limited_lag"], PLANT_LAG_S))
    for cost in ("enhanced", "standard"):
        for name, model_lag, plant_lag in cases:
            worst: tuple[float, dict | None] = (2.0, None)
            radius_case = 0.0
            for vx in SPEEDS:
                for scale in STIFFNESS_SCALES:
                    zeta, freq, radius = closed_loop(cost, model_lag, plant_lag, vx, scale, args.paper)
                    radius_case = max(radius_case, radius)
                    if zeta < worst[0]:
                        worst = (zeta, {"speed_mps": vx, "stiffness_scale": scale, "freq_hz": round(freq, 3)})
            key = f"{name}_{cost}" if name == "mismatch" else f"{cost}_{name}"
            out[f"{key}_min_damping"] = round(worst[0], 4)
            out[f"{key}_worst_at"] = worst[1]
            out[f"{key}_spectral_radius"] = round(radius_case, 4)
            if name != "mismatch":
                overall, radius_max = min(overall, worst[0]), max(radius_max, radius_case)
    # Robust stability: the car's tyres 0.6-1.6 x what the model (the RLS) has, the estimate in the
    # loop reading the difference as a push (what sets the estimate's time constant).
    radius_mismatch = max(mismatch_radius(settings(cost, PLANT_LAG_S, args.paper)) for cost in ("enhanced", "standard"))
    out["tyre_mismatch_spectral_radius"] = round(radius_mismatch, 4)
    out["min_damping_ratio"] = round(overall, 4)
    out["max_spectral_radius"] = round(radius_max, 5)
    out["grid_points"] = len(SPEEDS) * len(STIFFNESS_SCALES) * 4
    out.update(joint_damping(args.paper))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
