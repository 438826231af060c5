"""Metrics tables: ours beside the paper's, for the terminal (rich) and for Markdown/HTML."""

from __future__ import annotations

import math
from collections.abc import Sequence

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from avctl.sim.result import RunResult

TABLE_METRICS = (
    ("lateral_mse_m2", "lateral MSE [m^2]"),
    ("lateral_max_abs_m", "max |lateral error| [m]"),
    ("heading_mse_rad2", "heading MSE [rad^2]"),
    ("speed_mse_mps2", "speed MSE [(m/s)^2]"),
    ("pedal_reversals", "pedal reversals [count]"),
    ("longitudinal_jerk_rms_mps3", "longitudinal jerk RMS [m/s^3]"),
    ("energy_wh", "battery energy [Wh]"),
    ("energy_wh_per_km", "battery energy [Wh/km]"),
    ("global_y_mse_m2", "global Y MSE, equal time [m^2]"),
    ("max_sideslip_deg", "max side slip [deg]"),
    ("max_lateral_accel_mps2", "max lateral accel [m/s^2]"),
    ("steer_rate_max_rad_s", "max steering rate [rad/s]"),
    ("cones_hit", "cones hit [count]"),
    ("qp_failures", "QP failures [count]"),
    ("mpc_step_median_us", "MPC step median [us]"),
    ("real_time_factor", "real-time factor [x]"),
)


def fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if v == 0:
            return "0"
        return f"{v:.3g}" if 1e-3 <= abs(v) < 1e4 else f"{v:.2e}"
    return str(v)


def rows(results: Sequence[RunResult], labels: Sequence[str] | None = None) -> tuple[list[str], list[list[str]]]:
    """Header and rows: one row a metric, one column a run (headed by ``labels``, default its
    controller), then the paper's numbers."""
    sc = results[0].extras.get("scenario")
    paper = (sc.paper_metrics if sc is not None else None) or {}
    labels = labels or [f"{r.controller} (ours)" for r in results]
    header = ["metric", *labels] + [f"{c} (paper)" for c in paper]
    body = []
    for key, label in TABLE_METRICS:
        values = [r.metrics.get(key) for r in results]
        if all(v is None for v in values):
            continue
        body.append([label] + [fmt(v) for v in values] + [fmt(paper[c].get(key)) for c in paper])
    body.append(["status"] + [r.status for r in results] + ["" for _ in paper])
    return header, body


def print_table(
    results: Sequence[RunResult], console: Console | None = None, labels: Sequence[str] | None = None
) -> None:
    print_rows(*rows(results, labels), results[0].title, console)


def print_rows(
    header: Sequence[str], body: Sequence[Sequence[str]], title: str, console: Console | None = None
) -> None:
    """A table in the terminal: the first column left-aligned, the others right."""
    table = Table(title=title, show_lines=False)
    for i, h in enumerate(header):
        table.add_column(h, justify="left" if i == 0 else "right")
    for row in body:
        table.add_row(*(escape(cell) for cell in row))  # "[deg]" is a unit, not rich markup
    (console or Console()).print(table)


def markdown_table(results: Sequence[RunResult]) -> str:
    header, body = rows(results)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)
