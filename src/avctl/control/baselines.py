"""Classical steering laws, the peers of the LPV-MPC: pure pursuit, Stanley, and LQR.

Each maps the same :class:`~avctl.control.interfaces.LateralContext` to a road-wheel angle; the
coordinator applies the same angle and rate limits as the MPC's and runs the same PID speed loop.

* Pure pursuit (Coulter 1992): aim the rear axle at a point ``L_d`` ahead on the path,
  ``delta = atan(2 L sin(alpha) / L_d)``, with ``L_d = max(L_min, t_la v)``.
* Stanley (Thrun et al. 2006): ``delta = -e_psi - atan(k e_front / (v_soft + v))`` on the front axle's
  cross-track error, plus the path curvature's kinematic steer ``atan(L kappa)``.
* LQR (Rajamani 2012, ch. 3; Apollo's lateral controller): the four error states
  ``[e, e_dot, e_psi, e_psi_dot]`` of the bicycle model, ZOH at the sample time, the discrete Riccati
  equation solved at the current speed (gain scheduled), plus the curvature feed-forward with the
  understeer term.
"""

from __future__ import annotations

import math

import numpy as np

from avctl.control.interfaces import LateralContext
from avctl.settings.control import BaselineSettings


class PurePursuit:
    """Pure pursuit on the rear axle."""

    def __init__(self, settings: BaselineSettings, wheelbase_m: float, lr_m: float) -> None:
        self.s, self.wheelbase, self.lr = settings, wheelbase_m, lr_m

    name = "pure-pursuit"

    def reset(self) -> None:
        """Pure pursuit has no state."""

    def steer(self, ctx: LateralContext) -> float:
        m = ctx.meas
        ld = max(self.s.pure_pursuit_lookahead_min_m, self.s.pure_pursuit_lookahead_time_s * abs(m.vx_mps))
        xr = m.x_m - self.lr * math.cos(m.psi_rad)
        yr = m.y_m - self.lr * math.sin(m.psi_rad)
        # The path point at distance ld from the rear axle (near s + ld - lr along the path).
        gx, gy = ctx.path.position(ctx.s_m + ld - self.lr)
        alpha = math.atan2(float(gy) - yr, float(gx) - xr) - m.psi_rad
        dist = math.hypot(float(gx) - xr, float(gy) - yr)
        return math.atan2(2.0 * self.wheelbase * math.sin(alpha), max(dist, 1e-3))


class Stanley:
    """Stanley's front-axle law with the curvature's kinematic feed-forward."""

    def __init__(self, settings: BaselineSettings, wheelbase_m: float, lf_m: float) -> None:
        self.s, self.wheelbase, self.lf = settings, wheelbase_m, lf_m

    name = "stanley"

    def reset(self) -> None:
        """Stanley's law has no state."""

    def steer(self, ctx: LateralContext) -> float:
        m = ctx.meas
        fx = m.x_m + self.lf * math.cos(m.psi_rad)
        fy = m.y_m + self.lf * math.sin(m.psi_rad)
        p = ctx.path.project(fx, fy, m.psi_rad, s_guess=ctx.s_m)
        kappa = float(ctx.path.curvature_at(p.s_m))
        return (
            math.atan(self.wheelbase * kappa)
            - p.heading_error_rad
            - math.atan2(self.s.stanley_gain * p.lateral_error_m, self.s.stanley_softening_mps + abs(m.vx_mps))
        )


RESCHEDULE_SPEED_MPS = 0.2
"""Speed change that triggers a new Riccati solve of the LQR [m/s]."""
RESCHEDULE_STIFFNESS = 0.02
"""Relative stiffness change that triggers a new Riccati solve of the LQR [-]."""


class LQRSteering:
    """Gain-scheduled discrete LQR on the lateral error model with curvature feed-forward."""

    def __init__(
        self,
        settings: BaselineSettings,
        mass_kg: float,
        yaw_inertia_kgm2: float,
        lf_m: float,
        lr_m: float,
        sample_time_s: float,
    ) -> None:
        self.s = settings
        self.m, self.iz, self.lf, self.lr, self.ts = mass_kg, yaw_inertia_kgm2, lf_m, lr_m, sample_time_s
        self.q = np.diag(
            [settings.lqr_q_lateral, settings.lqr_q_lateral_rate, settings.lqr_q_heading, settings.lqr_q_heading_rate]
        )
        self._scheduled: tuple[np.ndarray, np.ndarray] | None = None

    def error_model(self, vx: float, cf: float, cr: float) -> tuple[np.ndarray, np.ndarray]:
        """Rajamani's error-state model (eq. 2.45) with axle stiffnesses 2 c_f, 2 c_r."""
        m, iz, lf, lr = self.m, self.iz, self.lf, self.lr
        caf, car = 2 * cf, 2 * cr
        a = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [0.0, -(caf + car) / (m * vx), (caf + car) / m, (-caf * lf + car * lr) / (m * vx)],
                [0.0, 0.0, 0.0, 1.0],
                [
                    0.0,
                    -(caf * lf - car * lr) / (iz * vx),
                    (caf * lf - car * lr) / iz,
                    -(caf * lf**2 + car * lr**2) / (iz * vx),
                ],
            ]
        )
        b = np.array([[0.0], [caf / m], [0.0], [caf * lf / iz]])
        return a, b

    def scheduled_gain(self, vx: float, cf: float, cr: float) -> np.ndarray:
        """The gain at this operating point, re-solved only when the speed has moved by more than
        ``RESCHEDULE_SPEED_MPS`` or a stiffness by more than ``RESCHEDULE_STIFFNESS`` since the last
        solve (the Riccati solve costs ~0.8 ms; the gain changes little between)."""
        point = np.array([vx, cf, cr])
        last = self._scheduled
        if (
            last is None
            or abs(vx - last[0][0]) > RESCHEDULE_SPEED_MPS
            or np.any(np.abs(point[1:] / last[0][1:] - 1.0) > RESCHEDULE_STIFFNESS)
        ):
            last = self._scheduled = (point, self.gain(vx, cf, cr))
        return last[1]

    def gain(self, vx: float, cf: float, cr: float) -> np.ndarray:
        from scipy.linalg import expm, solve_discrete_are  # only the LQR needs it: loaded on its first use

        a, b = self.error_model(vx, cf, cr)
        mm = np.zeros((5, 5))
        mm[:4, :4], mm[:4, 4:] = a, b
        phi = expm(mm * self.ts)
        ad, bd = phi[:4, :4], phi[:4, 4:]
        r = np.array([[self.s.lqr_r]])
        p = solve_discrete_are(ad, bd, self.q, r)
        return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)[0]

    name = "lqr"

    def reset(self) -> None:
        """Forget the scheduled gain."""
        self._scheduled = None

    def steer(self, ctx: LateralContext) -> float:
        m = ctx.meas
        vx = max(abs(m.vx_mps), 1.0)
        kappa = float(ctx.path.curvature_at(ctx.s_m))
        e, e_psi = ctx.lateral_error_m, ctx.heading_error_rad
        x = np.array([e, m.vy_mps + vx * e_psi, e_psi, m.r_rad_s - vx * kappa])
        k = self.scheduled_gain(vx, ctx.cf, ctx.cr)
        wheelbase = self.lf + self.lr
        caf, car = 2 * ctx.cf, 2 * ctx.cr
        understeer = self.lr * self.m / (caf * wheelbase) - self.lf * self.m / (car * wheelbase)
        ff = (
            wheelbase * kappa
            + understeer * vx**2 * kappa
            - k[2] * (self.lr * kappa - self.lf * self.m * vx**2 * kappa / (car * wheelbase))
        )
        return float(-k @ x + ff)
