"""Drive a CommonRoad scenario: the planning problem's start, a route to its goal, the road users.

    pip install 'avctl[commonroad]'
    python examples/commonroad_file.py path/to/DEU_A9-3_1_T-1.xml

CommonRoad's public scenarios: https://commonroad.in.tum.de/scenarios
"""

from __future__ import annotations

import sys

import avctl

if len(sys.argv) != 2:
    sys.exit("usage: python examples/commonroad_file.py SCENARIO.xml")

result = avctl.simulate(sys.argv[1])
m = result.metrics
print(f"{result.scenario}: {result.status} ({result.message})")
print(f"  goal reached: {m.get('goal_reached')}, time to goal: {m.get('time_to_goal_s', float('nan')):.1f} s")
print(f"  max |cross-track| {m['lateral_max_abs_m']:.3f} m, {m['distance_m']:.0f} m driven")
result.save("commonroad-run")  # metrics.json, trace.parquet, config.toml
