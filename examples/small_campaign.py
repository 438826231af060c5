"""A small Monte Carlo campaign from Python: the lane change with the car's mass and the road's
friction drawn at random, neither told to the controller; two local worker processes.

    python examples/small_campaign.py
"""

from __future__ import annotations

from pathlib import Path

import avctl

spec = Path("small_campaign.toml")
spec.write_text(
    """
[campaign]
name = "small"
scenario = "paper-lane-change"
controller = "e-mpc"
samples = 4
seed = 7

[random]
"vehicle.mass_kg" = { uniform = [1400.0, 1900.0] }
"scenario.mu" = { uniform = [0.6, 1.0] }
"""
)
if __name__ == "__main__":  # the worker processes import this file: run the campaign once
    rows = avctl.run_campaign(spec, "small-campaign", workers=2)
    cols = ["run_id", "status", "param.vehicle.mass_kg", "param.scenario.mu", "lateral_max_abs_m"]
    print(rows[cols].to_string(index=False))
    print(f"worst max |e_y|: {rows.lateral_max_abs_m.max():.3f} m; replay any row with its `command`")
