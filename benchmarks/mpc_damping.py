"""Why the E-MPC is the fragile one: the damping of its nominal closed loop.

Without active constraints the MPC is a linear state feedback, du_0 = -k xi. Closing it around its
own prediction model (the model equal to the plant) gives the closed-loop poles; the dominant complex
pair's damping ratio says how oscillatory the loop is before any model mismatch. At 15 m/s with
Table II's settings, for both costs, for the steering models in CASES. Last line: JSON.
"""

from __future__ import annotations

import json

import numpy as np

from avctl.control.lpv_model import BicycleParams
from avctl.control.mpc import LateralMPC, MPCSettings

CAR = BicycleParams(1575.0, 2875.0, 1.2, 1.6)
CF, CR, VX = 78600.0, 69700.0, 15.0


def feedback_gain(mpc: LateralMPC, n: int) -> np.ndarray:
    """The unconstrained first move's gain, du_0 = -k [x; u_prev], by linearity."""
    nc = mpc.settings.control_horizon
    k = np.zeros(n + 1)
    for i in range(n + 1):
        xi = np.zeros(n + 1)
        xi[i] = 1e-3
        qp = mpc.build_qp(xi[:n], xi[n], VX, CF, CR, np.zeros(mpc.settings.horizon))
        k[i] = np.linalg.solve(qp["H"][:nc, :nc], qp["f"][:nc])[0] / 1e-3
    return k


def dominant_damping(a_cl: np.ndarray, ts: float) -> tuple[float, float, float]:
    ev = np.linalg.eigvals(a_cl)
    complex_ev = ev[np.abs(ev.imag) > 1e-9]
    z = complex_ev[np.argmax(np.abs(complex_ev))]
    s = np.log(z) / ts
    return float(-s.real / abs(s)), float(abs(s.imag) / (2 * np.pi)), float(np.max(np.abs(ev)))


def settings(cost: str, lag: float) -> MPCSettings:
    return MPCSettings(
        cost=cost,
        steering_lag_s=lag,
        steer_max_rad=10.0,
        steer_step_max_rad=10.0,
        sideslip_steer_bound=False,
        sideslip_state_bound=False,
        lateral_error_max_m=1e6,
    )


# (name, the MPC model's steering lag, the plant's) [s]: the paper's instant steering; the car's
# 0.05 s lag known exactly; the rate-limited lag the MPC now assumes (rate_limited_lag, 0.1 s)
# around the unsaturated actuator (0.05 s) and around the saturated one (0.1 s).
CASES = (
    ("paper_model", 0.0, 0.0),
    ("lag_model", 0.05, 0.05),
    ("rate_lag_model", 0.1, 0.05),
    ("rate_lag_saturated", 0.1, 0.1),
)


def main() -> None:
    out = {}
    for cost in ("enhanced", "standard"):
        for name, model_lag, plant_lag in CASES:
            mpc = LateralMPC(CAR, settings(cost, model_lag))
            n = 5 if model_lag > 0 else 4
            a, b, _, _ = LateralMPC(CAR, settings(cost, plant_lag)).model(VX, CF, CR)
            k = feedback_gain(mpc, n)
            zeta, freq, radius = dominant_damping(a - b @ k[None, :], mpc.settings.sample_time_s)
            key = f"{cost}_{name}"
            out[f"{key}_damping"], out[f"{key}_freq_hz"], out[f"{key}_spectral_radius"] = zeta, freq, radius
            # A real pole near -1 alternates sign every step: the command chatters at Nyquist.
            ev = np.linalg.eigvals(a - b @ k[None, :])
            out[f"{key}_most_negative_real_pole"] = float(min(ev[np.abs(ev.imag) < 1e-9].real, default=0.0))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
