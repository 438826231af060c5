"""A first run's compilation on two cores.

numba compiles each kernel on its first call and keeps it in its on-disk cache; a kernel whose
callees another process has cached compiles only itself. A first run with an MPC compiles about
11 s of MPC kernels and 6 s of the rest (plant, speed law, estimators, planner, path), one after
the other, on one core. :func:`compile_first_run` splits them over two processes: here the MPC's
larger parts, then its QP assembly; in a forked child the MPC's model (4 s), then everything
else, by simulating a fraction of a second of the same run with a steering law that needs no
MPC. The run itself then finds everything in the cache. Nothing changes in what is computed,
only when it is compiled.
"""

from __future__ import annotations

import dataclasses
import logging
import warnings

import numpy as np

from avctl.control.estimation import axle_friction_observation, curve_evidence_below, fit_slip_curve
from avctl.control.lpv_model import BicycleParams, scheduled_model
from avctl.control.mpc import (
    LateralMPC,
    MPCSettings,
    assemble_qp,
    constraint_rows,
    cost_terms,
    riccati_cost_to_go,
    steady_states,
)
from avctl.forking import child_succeeded, fork_child, fork_pays
from avctl.settings.run import RunConfig
from avctl.vehicle.dynamics import kernel_params

MPC_LAWS = ("e-mpc", "mpc")
CHILD_LAW = "pure-pursuit"
"""The child's steering law: compiled kernels of its own it has none."""
CHILD_DURATION_S = 0.3
"""Enough for every kernel of a step to run once, and the planner to plan."""


def compile_first_run(scenario: str, cfg: RunConfig) -> bool:
    """Compile what a first run of ``cfg`` on ``scenario`` needs on two processes when it pays:
    an MPC drives, its kernel is not cached yet, and a second core is there (Linux only: a fork
    is not known safe elsewhere). Returns whether it did; a failure of the child only leaves its
    kernels to be compiled by the run, as without this."""
    if not _pays(cfg):
        return False
    child = fork_child(lambda: _compile_the_rest(scenario, cfg))
    if child is None:
        return False
    try:
        compile_mpc_parts()  # meanwhile the child compiles the model, which the QP's assembly calls
        compile_mpc()
    finally:
        child_succeeded(child)  # a failed child leaves its kernels to the run
    return True


def _compile_the_rest(scenario: str, cfg: RunConfig) -> None:
    """The child's part: the MPC's model, then everything else a run compiles."""
    # Its brief run is not the user's: none of its messages go to the run's log or the console.
    logging.disable(logging.CRITICAL)
    warnings.simplefilter("ignore")
    scheduled_model(10.0, 5e4, 5e4, 1500.0, 2500.0, 1.2, 1.5, 0.05, True, 0.05)
    # The friction estimate's kernel runs once the tyres slide: later than a brief run.
    params = kernel_params(cfg.nominal.vehicle)
    axle_friction_observation(3000.0, 0.05, 4000.0, 4000.0, 1.0, 0.05, params)
    # So do the slip curve's fit and its likelihood ratio (``friction.observation = "curve"``).
    samples = np.zeros((7, 4))
    samples[:, :3] = np.array([[0.02, 0.04, 0.06], [0.0] * 3, [2000.0, 3500.0, 4200.0], [4000.0] * 3,
                               [4000.0] * 3, [0.0] * 3, [100.0] * 3])  # fmt: skip
    k, _mu, _sd, chi2, n = fit_slip_curve(samples, 1.0, 1.0, 0.1, 1.0, params)
    curve_evidence_below(samples, k, 0.5, chi2, n, params)
    _simulate_briefly(scenario, cfg)


def compile_mpc() -> None:
    """Compile (or load) the MPC's kernel: one step at the argument types every MPC step uses."""
    mpc = LateralMPC(BicycleParams(1500.0, 2500.0, 1.2, 1.5), MPCSettings(steering_lag_s=0.05))
    n_p = mpc.settings.horizon
    mpc.step(np.zeros(5), 0.0, 10.0, 5e4, 5e4, np.zeros(n_p), np.zeros((n_p, 2)), 1.0, np.zeros(2))


def compile_mpc_parts() -> None:
    """Compile the QP assembly's larger callees at the argument types it calls them with (a test
    holds them to it: one signature each after :func:`compile_mpc`)."""
    n, n_p, n_c, n_z = 6, 9, 9, 10
    a, col = np.eye(n) + np.random.default_rng(0).normal(0.0, 0.1, (n, n)), np.ones((n, 1))  # regular
    stages, states = np.zeros(n_p), np.zeros((n_p, n))
    steady_states(a, col, stages, np.zeros(n))
    riccati_cost_to_go(a, col, np.eye(n), 1.0)
    theta = np.zeros((n_p, n, n_c))
    outputs, per_move = np.zeros((n_p, 4)), np.zeros((n_p, 4, n_c))
    cost_terms(outputs, outputs, per_move, theta, states, outputs, np.ones(n_c), a, np.zeros(n), n_z)
    rows = np.array([0, 3, 2], dtype=np.int64)
    constraint_rows(states, theta, 0.0, n_c, n_z, True, 1.0, 0.1, np.ones(n_c), rows, np.ones(3))


def _pays(cfg: RunConfig) -> bool:
    return cfg.run.controller in MPC_LAWS and fork_pays() and not _cached(assemble_qp)


def _cached(dispatcher: object) -> bool:
    """Whether numba's cache holds a fresh entry of ``dispatcher`` (its private index: on any
    surprise, say yes, and nothing is split)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - a numba without this layout: no split, as before
        return True


def _simulate_briefly(scenario: str, cfg: RunConfig) -> None:
    from avctl.sim.loop import scenario_for, simulate

    brief = dataclasses.replace(
        cfg,
        run=dataclasses.replace(cfg.run, controller=CHILD_LAW),
        scenario=dataclasses.replace(cfg.scenario, duration_s=CHILD_DURATION_S),
    )
    simulate(scenario_for(scenario, brief), brief)
