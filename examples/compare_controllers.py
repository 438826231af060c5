"""Compare the E-MPC with the standard MPC and the LQR on a wet road the controllers are not told of.

python examples/compare_controllers.py
"""

from __future__ import annotations

import avctl

# scenario.mu is the road's friction; the controllers keep assuming a dry road (nominal.mu = 1).
results = avctl.compare("paper-lane-change", ["e-mpc", "mpc", "lqr"], overrides=["scenario.mu=0.6"])
print(f"{'controller':<10} {'status':<8} {'max |e_y| [m]':>14} {'lateral MSE [m2]':>17} {'speed MSE':>10}")
for r in results:
    m = r.metrics
    print(
        f"{r.controller:<10} {r.status:<8} {m['lateral_max_abs_m']:>14.4f} {m['lateral_mse_m2']:>17.3g}"
        f" {m['speed_mse_mps2']:>10.3g}"
    )
