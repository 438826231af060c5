"""Run the paper's lane change with the E-MPC, print its metrics, and write its figures.

python examples/run_and_plot.py
"""

from __future__ import annotations

import avctl

result = avctl.simulate("paper-lane-change", controller="e-mpc")
print(f"{result.scenario} / {result.controller}: {result.status}")
for key in ("lateral_mse_m2", "lateral_max_abs_m", "heading_mse_rad2", "speed_mse_mps2", "energy_wh_per_km"):
    print(f"  {key:<20} {result.metrics[key]:.4g}")

figures = result.plot("lane-change-figures")  # speed.png, lateral.png, xy.png, ... and the Figures
print("wrote", ", ".join(f"lane-change-figures/{name}.png" for name in figures))

# The trace is a pandas DataFrame, one row a controller step (columns and units: docs, "Results").
trace = result.trace
print(trace[["t_s", "vx_mps", "lateral_error_m", "steer_cmd_rad"]].describe().loc[["mean", "max"]])
