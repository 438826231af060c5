"""What the loop drives by when a planner fails (raises, overruns its budget, returns nonsense):
the last plan while it lasts, then :func:`braking_plan` along its path."""

from __future__ import annotations

import numpy as np

from avctl.planning.interfaces import Observation, Plan

BRAKING_DECEL_MPS2 = 4.0
"""Deceleration of the braking plan [m/s^2] (firm, well inside the tyres' grip on a dry road)."""


def braking_plan(previous: Plan, obs: Observation, note: str, horizon_s: float = 5.0, step_s: float = 0.1) -> Plan:
    """A stop at ``BRAKING_DECEL_MPS2`` along ``previous``'s path, from the car's station on it."""
    path = previous.path
    m = obs.meas
    s0 = path.project(m.x_m, m.y_m).s_m
    v0 = max(m.vx_mps, 0.0)
    tau = step_s * np.arange(round(horizon_s / step_s) + 1)
    t_stop = v0 / BRAKING_DECEL_MPS2
    v = np.maximum(v0 - BRAKING_DECEL_MPS2 * tau, 0.0)
    moving = np.minimum(tau, t_stop)
    s = s0 + v0 * moving - 0.5 * BRAKING_DECEL_MPS2 * moving**2
    a = np.where(tau < t_stop, -BRAKING_DECEL_MPS2, 0.0)
    x, y = path.position(s)
    route_s = previous.route_s_m
    return Plan(
        obs.t_s + tau, np.asarray(x), np.asarray(y), path.heading_at(s), v, a, path.curvature_at(s), path,
        timed=True, route_s_m=route_s, kind="brake", note=note,
    )  # fmt: skip
