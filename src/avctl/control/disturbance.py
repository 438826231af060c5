"""The MPC's disturbance estimate (offset-free MPC; ours, not the paper's).

Whatever pushes the car that the bicycle model (eq. 8) does not predict, a crosswind, a bank, the
tyres' departure from the linear law the RLS fits, shows in the one-step prediction error of the
lateral velocity and the yaw rate. We lump it into a constant lateral and yaw acceleration
``d = [a_y, r_dot]`` added to eq. 8 and estimate it from that error (Pannocchia and Rawlings 2003;
Maeder, Borrelli and Morari 2009)::

    d+ = d + L G_s^-1 (x_s - x_s_predicted)        (x_s = [v_y, r]; G_s: G's rows of v_y and r)

with ``L = 1 - exp(-T_s / tau)``. The MPC then predicts with ``d`` held over its horizon, so the
cost's weights need not be high-gain to hold the car against a steady push: they can be chosen for
damping. Around the nominal model the estimate's error decays by ``1 - L`` a step whatever the
feedback, so the closed loop's poles are the MPC's and ``1 - L`` (``benchmarks/mpc_damping.py``
closes the loop with the estimate in it).
"""

from __future__ import annotations

import math

import numpy as np

from avctl.control.lpv_model import LX

LATERAL_ACCEL_MAX_MPS2 = 3.0
"""The estimate's bound on ``a_y`` [m/s^2]: a gale's side force on a car is 1-2 m/s^2; beyond
that the error is the tyres at their limit, which steering harder does not cure."""
YAW_ACCEL_MAX_RAD_S2 = 1.5
"""The bound on ``r_dot`` [rad/s^2]: the same side force 0.5-1 m from the CG."""
MIN_SPEED_MPS = 2.0
"""Below this the model is scheduled at its floor and its prediction means little: the estimate
decays instead."""

VY, R = int(LX.VY), int(LX.R)


class DisturbanceObserver:
    """Estimates ``d = [a_y, r_dot]`` from the MPC's own one-step predictions."""

    def __init__(self, time_constant_s: float, sample_time_s: float) -> None:
        self.gain = 1.0 - math.exp(-sample_time_s / time_constant_s)
        self.reset()

    def reset(self) -> None:
        self.d = np.zeros(2)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None

    def update(self, x: np.ndarray, u_applied: float, vx: float) -> np.ndarray:
        """The estimate after measuring the state ``x`` (the MPC's, ``[v_y, e_psi, r, e_y, ...]``),
        the last step's command having been ``u_applied`` [rad] at speed ``vx`` [m/s]."""
        if self._last is None or vx < MIN_SPEED_MPS or not np.all(np.isfinite(x)):
            self.d *= 1.0 - self.gain
            return self.d
        free, move, g, u_prev = self._last
        du = u_applied - u_prev
        miss_vy = float(x[VY] - (free[VY] + move[VY] * du))
        miss_r = float(x[R] - (free[R] + move[R] * du))
        # G_s^-1 (miss) for the 2 x 2 G_s = [[g00, g01], [g10, g11]] (rows v_y, r), by Cramer's rule.
        g00, g01, g10, g11 = g[VY, 0], g[VY, 1], g[R, 0], g[R, 1]
        det = g00 * g11 - g01 * g10
        d_ay = self.d[0] + self.gain * (g11 * miss_vy - g01 * miss_r) / det
        d_yaw = self.d[1] + self.gain * (g00 * miss_r - g10 * miss_vy) / det
        self.d = np.array([
            min(max(d_ay, -LATERAL_ACCEL_MAX_MPS2), LATERAL_ACCEL_MAX_MPS2),
            min(max(d_yaw, -YAW_ACCEL_MAX_RAD_S2), YAW_ACCEL_MAX_RAD_S2),
        ])  # fmt: skip
        return self.d

    def predicted(self, next_free: np.ndarray, next_move: np.ndarray, g: np.ndarray, u_prev: float) -> None:
        """Remember this step's one-step prediction (:class:`~avctl.control.mpc.MPCStep`) from the
        last input ``u_prev``."""
        self._last = (next_free, next_move, g, u_prev)
