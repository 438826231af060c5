"""Figures like the paper's (Fig. 4-8) and ours beyond it; each takes one or more run results.

Every function returns a matplotlib Figure and never shows it; ``save_figures`` writes the set.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from matplotlib.figure import Figure

from avctl.forking import child_succeeded, fork_child
from avctl.report.canvas import RUN_MARGINS_IN, subplots


class RunResult(Protocol):
    """What a figure reads of a run (:class:`avctl.sim.result.RunResult` has it all)."""

    controller: str
    trace: Any  # pandas.DataFrame
    extras: dict[str, Any]

    @property
    def title(self) -> str: ...


PAPER_STYLE = {"color": "0.45", "ls": "--", "lw": 1.2}
REF_STYLE = {"color": "k", "ls": ":", "lw": 1.5}


def _label(r: RunResult) -> str:
    return f"{r.controller} (ours)"


def _paper_trace(results: Sequence[RunResult]):  # type: ignore[no-untyped-def]
    sc = results[0].extras.get("scenario")
    return None if sc is None else sc.reference


def fig_speed(results: Sequence[RunResult]) -> Figure:
    """Wind, speed tracking and pedal commands (paper Fig. 4 and 7)."""
    fig, ax = subplots(3, 1, figsize=(9, 8), sharex=True, margins_in=(0.85, 0.85, 0.55, 0.5))
    r0 = results[0]
    tr = r0.trace
    ax[0].plot(tr.t_s, tr.wind_speed_mps * 3.6, color="tab:blue")
    ax[0].set_ylabel("wind speed [km/h]", color="tab:blue")
    tw = ax[0].twinx()
    tw.plot(tr.t_s, np.degrees(tr.wind_from_rad), color="tab:orange")
    tw.set_ylabel("wind from [deg]", color="tab:orange")
    ax[1].plot(tr.t_s, tr.v_ref_scenario_mps, **REF_STYLE, label="scenario reference")
    ax[1].plot(tr.t_s, tr.v_ref_mps, color="k", lw=0.8, label="planned (eq. 12)")
    ref = _paper_trace(results)
    if ref is not None and "vx_PSO_PID_mps" in ref:
        ok = ref.t_s > 0  # the trace's t = 0 sample is a logging artefact
        ax[1].plot(ref.t_s[ok], ref.vx_PSO_PID_mps[ok], **PAPER_STYLE, label="paper PSO-PID (CarSim)")
    for r in results:
        ax[1].plot(r.trace.t_s, r.trace.vx_mps, label=_label(r))
        ax[2].plot(r.trace.t_s, r.trace.throttle_cmd, label=f"throttle, {r.controller}")
        ax[2].plot(r.trace.t_s, -r.trace.brake_cmd_mpa, label=f"-brake [MPa], {r.controller}")
    ax[1].set_ylabel("speed [m/s]")
    ax[1].legend(fontsize=8)
    ax[2].set_ylabel("pedals [-], [MPa]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"{r0.title}: wind, speed tracking and pedals")
    return fig


def fig_lateral(results: Sequence[RunResult]) -> Figure:
    """Lateral position, errors and steering (paper Fig. 5 and 8)."""
    fig, ax = subplots(4, 1, figsize=(9, 10), sharex=True, margins_in=RUN_MARGINS_IN)
    r0 = results[0]
    sc = r0.extras.get("scenario")
    ref = _paper_trace(results)
    if ref is not None and "y_ref_m" in ref:
        ax[0].plot(ref.t_s, ref.y_ref_m, **REF_STYLE, label="reference")
        ax[0].plot(ref.t_s, ref.y_EMPC_m, **PAPER_STYLE, label="paper E-MPC (CarSim)")
        ax[1].plot(ref.t_s, ref.y_EMPC_m - ref.y_ref_m, **PAPER_STYLE, label="paper E-MPC, y - y_ref")
        ax[1].plot(ref.t_s, ref.y_MPC_m - ref.y_ref_m, color="0.7", ls="-.", lw=1, label="paper MPC, y - y_ref")
    elif ref is not None and "Y_ref_m" in ref:
        ax[0].plot(ref.t_s, ref.Y_ref_m, **REF_STYLE, label="reference")
        ax[0].plot(ref.t_s, ref.Y_EMPC_m, **PAPER_STYLE, label="paper E-MPC (CarSim)")
    elif sc is not None:
        px, py = sc.path.position(r0.trace.s_m.to_numpy())
        ax[0].plot(r0.trace.t_s, py, **REF_STYLE, label="path at the car's s")
    for r in results:
        tr = r.trace
        ax[0].plot(tr.t_s, tr.y_m, label=_label(r))
        ax[1].plot(tr.t_s, tr.lateral_error_m, label=f"{_label(r)}, cross-track")
        ax[2].plot(tr.t_s, np.degrees(tr.heading_error_rad), label=_label(r))
        ax[3].plot(tr.t_s, np.degrees(tr.steer_cmd_rad), label=f"command, {r.controller}")
        ax[3].plot(tr.t_s, np.degrees(tr.delta_rad), lw=0.8, label=f"road wheel, {r.controller}")
    ax[0].set_ylabel("Y [m]")
    ax[1].set_ylabel("lateral error [m]")
    ax[2].set_ylabel("heading error [deg]")
    ax[3].set_ylabel("steering [deg]")
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle(f"{r0.title}: lateral tracking")
    return fig


def fig_xy(results: Sequence[RunResult]) -> Figure:
    """The trajectory over the path (paper Fig. 6), with cones for gated tracks."""
    fig, ax = subplots(figsize=(8, 7), margins_in=RUN_MARGINS_IN)
    sc = results[0].extras.get("scenario")
    if sc is not None:
        ax.plot(sc.path.x, sc.path.y, **REF_STYLE, label="path")
        if sc.cones is not None:
            ax.plot(sc.cones[:, 0], sc.cones[:, 1], "^", color="tab:orange", ms=5, label="cones")
    for r in results:
        ax.plot(r.trace.x_m, r.trace.y_m, label=_label(r))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.legend(fontsize=8)
    ax.set_title(f"{results[0].title}: trajectory")
    return fig


def fig_stiffness(results: Sequence[RunResult]) -> Figure:
    """RLS estimates (eq. 9-11) against the plant's cornering stiffness at its current loads, and
    the friction each controller plans with against the road's."""
    fig, ax = subplots(3, 1, figsize=(9, 8), sharex=True, margins_in=RUN_MARGINS_IN)
    tr = results[0].trace
    for i, (hat, true, name) in enumerate(
        (("cf_hat_n_rad", "cf_true_n_rad", "front"), ("cr_hat_n_rad", "cr_true_n_rad", "rear"))
    ):
        ax[i].plot(tr.t_s, tr[true] / 1e3, **REF_STYLE, label="plant (linear, at current load)")
        for r in results:
            ax[i].plot(r.trace.t_s, r.trace[hat] / 1e3, label=f"RLS, {r.controller}")
        ax[i].set_ylabel(f"{name} c [kN/rad per tyre]")
        ax[i].legend(fontsize=8)
    ax[2].plot(tr.t_s, tr.mu, **REF_STYLE, label="road (the plant's truth)")
    for r in results:
        ax[2].plot(r.trace.t_s, r.trace.mu_hat, label=f"planned with, {r.controller}")
    ax[2].set_ylabel("friction mu [-]")
    ax[2].legend(fontsize=8)
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"{results[0].title}: cornering stiffness and friction estimates")
    return fig


def fig_sideslip(results: Sequence[RunResult]) -> Figure:
    """Side slip against its bound (eq. 13), steering against its bound (eq. 15)."""
    fig, ax = subplots(2, 1, figsize=(9, 6), sharex=True, margins_in=RUN_MARGINS_IN)
    tr = results[0].trace
    for sign in (1, -1):
        ax[0].plot(tr.t_s, sign * np.degrees(tr.sideslip_bound_rad), "k--", lw=1)
        ax[1].plot(tr.t_s, sign * np.degrees(tr.steer_bound_rad), "k--", lw=1)
    for r in results:
        ax[0].plot(r.trace.t_s, np.degrees(r.trace.sideslip_rad), label=r.controller)
        ax[1].plot(r.trace.t_s, np.degrees(r.trace.steer_cmd_rad), label=r.controller)
    ax[0].set_ylabel("side slip [deg]")
    ax[1].set_ylabel("steering command [deg]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    fig.suptitle(f"{results[0].title}: side slip and steering within their bounds (dashed)")
    return fig


def fig_timing(results: Sequence[RunResult]) -> Figure:
    """MPC step time per step (model, discretisation, condensing, QP)."""
    fig, ax = subplots(figsize=(9, 3.5), margins_in=RUN_MARGINS_IN)
    for r in results:
        ax.plot(r.trace.t_s, r.trace.controller_step_us, lw=0.8, label=f"{r.controller}: whole controller step")
        if np.isfinite(r.trace.mpc_step_us).any():
            ax.plot(r.trace.t_s, r.trace.mpc_step_us, lw=0.8, label=f"{r.controller}: MPC step")
    ax.axhline(50e3, color="0.5", ls="--", lw=1)
    ax.text(0.0, 50e3, " paper: 20 Hz", va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("time [us]")
    ax.set_xlabel("time [s]")
    ax.legend(fontsize=8)
    return fig


FIGURES = {
    "speed": fig_speed,
    "lateral": fig_lateral,
    "xy": fig_xy,
    "stiffness": fig_stiffness,
    "sideslip": fig_sideslip,
    "timing": fig_timing,
}


def save_figures(results: Sequence[RunResult], directory: str | Path, dpi: int = 110) -> list[Path]:
    """Write every figure as ``<name>.png`` into ``directory``; returns the paths.

    On Linux with a second core, a forked child draws every other figure meanwhile (drawing is
    most of a warm ``avctl run``'s time: 0.85 s of 2.7); if it fails, its figures are drawn here,
    where an error shows.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    names = list(FIGURES)
    child = fork_child(lambda: _draw_all(names[1::2], results, d, dpi)) if len(names) > 1 else None
    try:
        _draw_all(names if child is None else names[::2], results, d, dpi)
    finally:
        child_failed = child is not None and not child_succeeded(child)
    if child_failed:
        _draw_all(names[1::2], results, d, dpi)
    return [d / f"{name}.png" for name in names]


def _draw_all(names: list[str], results: Sequence[RunResult], directory: Path, dpi: int) -> None:
    for name in names:
        # zlib level 1: a third of the default's (6) encoding time, for files ~1.5x the size.
        FIGURES[name](results).savefig(directory / f"{name}.png", dpi=dpi, pil_kwargs={"compress_level": 1})
