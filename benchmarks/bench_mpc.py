"""LPV-MPC step time: 10,000 steps at random states, speeds (5-30 m/s) and stiffnesses.

Times the whole step (model update, ZOH discretisation, condensing, DAQP) and, in the same process,
the same QP written in cvxpy (parameterised with DPP, warm, its default QP solver) on a subset.
Solutions are compared with cvxpy's answer at tight tolerances (Clarabel, 1e-10); the default
solver's (OSQP at its default tolerances) difference is reported too.
The joint LPV-MPC (``joint-mpc``: steering and acceleration in one QP) is timed beside it on the
same random states (with random reference speeds and path curvatures), and its QP cross-checked
with cvxpy's tight solve likewise.
Last line: JSON {"mpc_step_median_us", "mpc_step_p99_us", "cvxpy_step_median_us",
"speedup_vs_cvxpy", "max_solution_diff", "joint_step_median_us", "joint_over_lateral",
"joint_max_solution_diff", ...}. Goals: median <= 150 us, p99 <= 500 us, speedup >= 20, solutions
equal to 1e-6; the joint step at most 2x the lateral one.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from avctl.control.joint_mpc import JointLimits, JointMPC
from avctl.control.lpv_model import BicycleParams
from avctl.control.mpc import LateralMPC, MPCSettings
from avctl.settings.control import JointSettings


def cvxpy_problem(n_z: int, n_general: int):  # type: ignore[no-untyped-def]
    import cvxpy as cp

    z = cp.Variable(n_z)
    m = cp.Parameter((n_z, n_z))  # H = 2 M'M ... written as 1/2 z'Hz = ||M z||^2 with M = chol(H/2)'
    c = cp.Parameter(n_z)
    a = cp.Parameter((n_general, n_z))
    bu = cp.Parameter(n_z + n_general)
    bl = cp.Parameter(n_z + n_general)
    cons = [z <= bu[:n_z], z >= bl[:n_z], a @ z <= bu[n_z:], a @ z >= bl[n_z:]]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(m @ z) + c @ z), cons)
    return prob, z, (m, c, a, bu, bl)


def joint_cross_check(joint: JointMPC, cases: list, **solve_kw) -> list[float]:  # type: ignore[no-untyped-def]
    """The joint QP of each case solved by cvxpy (tight): the largest difference of its moves."""
    import cvxpy

    diffs = []
    for (x, u, v, cf, cr, kappa, v_ref, v_now), out in cases:
        if not out.status.ok or out.fallback:
            continue
        qp = joint.build_qp(x, u, v, cf, cr, kappa, v_ref, v_now, None, 0.0, None, 1.0, np.zeros(2), 0.0)
        prob, z, (m, c, a, bu, bl) = cvxpy_problem(len(qp["f"]), qp["A"].shape[0])
        m.value = np.linalg.cholesky(qp["H"] / 2).T
        c.value, a.value = qp["f"], qp["A"]
        bu.value, bl.value = np.minimum(qp["bu"], 1e6), np.maximum(qp["bl"], -1e6)
        try:
            prob.solve(**solve_kw)
        except cvxpy.SolverError:  # counted by what is left out of "joint_compared"
            continue
        if prob.status == "optimal":
            n = 2 * joint.n_c
            diffs.append(float(np.max(np.abs(z.value[:n] - np.concatenate((out.du_steer, out.du_accel))))))
    return diffs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--cvxpy-steps", type=int, default=300)
    parser.add_argument("--cost", default="enhanced")
    args = parser.parse_args()
    car = BicycleParams(1575.0, 2875.0, 1.2, 1.6)
    settings = MPCSettings(cost=args.cost, steering_lag_s=0.05)
    mpc = LateralMPC(car, settings)
    rng = np.random.default_rng(0)

    def sample():  # type: ignore[no-untyped-def]
        x = rng.normal(0, [0.2, 0.02, 0.05, 0.2, 0.03])
        return (
            x,
            float(rng.uniform(-0.05, 0.05)),
            float(rng.uniform(5, 30)),
            float(rng.uniform(4e4, 1.1e5)),
            float(rng.uniform(4e4, 1.1e5)),
            rng.normal(0, 0.05, settings.horizon),
        )

    joint = JointMPC(car, settings, JointSettings(), JointLimits(3.0, 10.0, 10.0, (0.3, 0.15)))

    def joint_case(case):  # type: ignore[no-untyped-def]
        """The same state, with a reference speed and a curvature along the horizon."""
        x, u, v, cf, cr, r_ref = case
        v_ref = v + float(rng.normal(0, 0.5)) + np.cumsum(rng.normal(0, 0.05, settings.horizon))
        return (x, (u, float(rng.uniform(-1, 1))), v, cf, cr, r_ref / v, v_ref, float(v_ref[0]))

    for _ in range(50):  # warm-up: compile and caches
        mpc.step(*sample())
        joint.step(*joint_case(sample()))
    times, joint_times, cases, joint_cases = [], [], [], []
    for k in range(args.steps):
        case = sample()
        both = joint_case(case)
        t0 = time.perf_counter()
        out = mpc.step(*case)
        t1 = time.perf_counter()
        joint_out = joint.step(*both)
        t2 = time.perf_counter()
        times.append(t1 - t0)
        joint_times.append(t2 - t1)
        if k < args.cvxpy_steps:
            cases.append((case, out))
            joint_cases.append((both, joint_out))
    us = np.array(times) * 1e6
    joint_us = np.array(joint_times) * 1e6

    import cvxpy

    prob, z, (m, c, a, bu, bl) = cvxpy_problem(mpc.n_z, mpc.n_general)

    def run_cvxpy(**solve_kw):  # type: ignore[no-untyped-def]
        times, diffs, first, statuses = [], [], [], {}
        for case, out in cases:
            t0 = time.perf_counter()
            qp = mpc.build_qp(*case)  # the same model update and condensing, then cvxpy's solve
            m.value = np.linalg.cholesky(qp["H"] / 2).T
            c.value = qp["f"]
            a.value = qp["A"]
            bu.value = np.minimum(qp["bu"], 1e6)
            bl.value = np.maximum(qp["bl"], -1e6)
            try:
                prob.solve(warm_start=True, **solve_kw)
            except cvxpy.SolverError:  # counted, as a user of cvxpy would meet it
                statuses["solver_error"] = statuses.get("solver_error", 0) + 1
                continue
            times.append(time.perf_counter() - t0)
            statuses[prob.status] = statuses.get(prob.status, 0) + 1
            if prob.status in ("optimal", "optimal_inaccurate") and out.status.ok:
                du = z.value[: settings.control_horizon]
                diffs.append(float(np.max(np.abs(du - out.du_sequence))))
                first.append(abs(float(du[0]) - float(out.du_sequence[0])))
        return np.array(times[10:]) * 1e6, diffs, first, statuses, prob.solver_stats.solver_name

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # OSQP's "solution may be inaccurate" is part of what we measure
        default_us, default_diffs, default_first, default_status, default_solver = run_cvxpy()
        tight = {"solver": "CLARABEL", "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
        tight_us, tight_diffs, tight_first, tight_status, tight_solver = run_cvxpy(**tight)
        joint_diffs = joint_cross_check(joint, joint_cases, **tight)
    result = {
        "mpc_step_median_us": float(np.median(us)),
        "mpc_step_p99_us": float(np.percentile(us, 99)),
        "cvxpy_step_median_us": float(np.median(default_us)),
        "speedup_vs_cvxpy": float(np.median(default_us) / np.median(us)),
        "max_solution_diff": float(np.max(tight_diffs)),
        "max_applied_move_diff": float(np.max(tight_first)),
        "cvxpy_solver": default_solver,
        "max_solution_diff_default_solver": float(np.max(default_diffs)),
        "max_applied_move_diff_default_solver": float(np.max(default_first)),
        "cvxpy_statuses": {"default": default_status, "tight": tight_status},
        "cvxpy_tight_solver": tight_solver,
        "cvxpy_tight_step_median_us": float(np.median(tight_us)),
        "compared": len(tight_diffs),
        "steps": args.steps,
        "cost": args.cost,
        "joint_step_median_us": float(np.median(joint_us)),
        "joint_step_p99_us": float(np.percentile(joint_us, 99)),
        "joint_over_lateral": float(np.median(joint_us) / np.median(us)),
        "joint_max_solution_diff": float(np.max(joint_diffs)),
        "joint_compared": len(joint_diffs),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
