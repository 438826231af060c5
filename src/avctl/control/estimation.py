"""Recursive least squares for the cornering stiffnesses (eq. 9-11).

One scalar RLS per axle on ``|F_y| / 2 = c |alpha|`` (eq. 9 per tyre; the axle force is split over
its two tyres, the convention of the LPV model). Because the two axles' regressors are decoupled
(eq. 11's phi is diagonal), two scalar filters are exactly eq. 10-11's 2-parameter RLS.

Safeguards beyond the paper: a dead zone at small ``|alpha|`` (no information there, and noise
would drag the estimate), an upper slip limit (beyond it the tyre is saturated and the secant is
not a cornering stiffness), a cap on the covariance (no wind-up during long straight stretches),
and bounds on the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avctl.config import check_positive, check_range


@dataclass(frozen=True)
class RLSSettings:
    """Settings of the cornering-stiffness estimator."""

    enabled: bool = True
    """Estimate online; off keeps the initial stiffnesses."""
    forgetting_factor: float = 0.98
    """Forgetting factor per update (at the 10 Hz control rate: a ~5 s memory). [code]'s
    1 - 3e-4 per update would remember ~5 minutes at 10 Hz and could not follow a change within
    the paper's 8.6 s run."""
    initial_covariance: float = 1.0e4
    """Initial (and largest) covariance P0 of each scalar filter [1/rad^2]. [code]."""
    slip_dead_zone_rad: float = 0.005
    """No update while |alpha| is below this [rad]."""
    slip_max_rad: float = 0.05
    """No update while |alpha| is above this (saturated tyre) [rad]."""
    stiffness_min_n_rad: float = 10000.0
    """Lower bound of the estimate, per tyre [N/rad]."""
    stiffness_max_n_rad: float = 300000.0
    """Upper bound of the estimate, per tyre [N/rad]."""
    initial_scale: float = 1.0
    """Initial guess as a multiple of the car's nominal stiffness (campaigns sweep it)."""

    def __post_init__(self) -> None:
        check_range(self, "forgetting_factor", 0.5, 1.0)
        check_positive(self, "initial_covariance", "slip_max_rad", "stiffness_min_n_rad", "initial_scale")
        check_range(self, "slip_dead_zone_rad", 0.0, self.slip_max_rad)
        if not self.stiffness_max_n_rad > self.stiffness_min_n_rad:
            raise ValueError("stiffness_max_n_rad must exceed stiffness_min_n_rad")


class StiffnessRLS:
    """Per-tyre front and rear cornering stiffness estimates [N/rad]."""

    def __init__(self, cf0: float, cr0: float, settings: RLSSettings | None = None) -> None:
        self.settings = settings or RLSSettings()
        self._initial = np.array([cf0, cr0]) * self.settings.initial_scale
        self.reset()

    def reset(self) -> None:
        s = self.settings
        self.theta = np.clip(self._initial.copy(), s.stiffness_min_n_rad, s.stiffness_max_n_rad)
        self.p = np.full(2, s.initial_covariance)
        self.updates = np.zeros(2, dtype=int)

    @property
    def cf(self) -> float:
        return float(self.theta[0])

    @property
    def cr(self) -> float:
        return float(self.theta[1])

    def update(
        self, fy_front_axle_n: float, fy_rear_axle_n: float, alpha_front_rad: float, alpha_rear_rad: float
    ) -> tuple[float, float]:
        """One RLS step per axle (eq. 10); returns the (c_f, c_r) estimates."""
        s = self.settings
        if not s.enabled:
            return self.cf, self.cr
        z = np.abs([fy_front_axle_n, fy_rear_axle_n]) / 2.0
        phi = np.abs([alpha_front_rad, alpha_rear_rad])
        for i in range(2):
            if not (np.isfinite(z[i]) and np.isfinite(phi[i])) or not s.slip_dead_zone_rad <= phi[i] <= s.slip_max_rad:
                continue
            lam = s.forgetting_factor
            k = self.p[i] * phi[i] / (lam + phi[i] * self.p[i] * phi[i])
            self.theta[i] += k * (z[i] - phi[i] * self.theta[i])
            self.p[i] = min((self.p[i] - k * phi[i] * self.p[i]) / lam, s.initial_covariance)
            self.theta[i] = min(max(self.theta[i], s.stiffness_min_n_rad), s.stiffness_max_n_rad)
            self.updates[i] += 1
        return self.cf, self.cr
