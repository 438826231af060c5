"""Curvature and friction speed planner (eq. 12) with steering, lateral and acceleration limits.

Eq. 12 caps the speed on a curve of curvature kappa, friction mu and bank phi:
``v_max = sqrt(g / |kappa| (tan(phi) + mu) / (1 - mu tan(phi)))``, where phi counts positive when
the road slopes down toward the inside of the curve. (The paper writes phi for tan(phi) and calls
the bank "camber".) The mu is the one the controller assumes (``nominal.mu``), not the road's.

Ours, beyond eq. 12, each read off the controller's nominal car (:class:`SteeringDemand`):

* a lateral-acceleration cap ``v^2 |kappa| <= a_lat_max`` (comfort, and a reserve when the road is
  slipperier than assumed);
* a steering cap: the steady-state steering ``delta = atan(L kappa) + K v^2 kappa`` (K the
  understeer gradient) must stay within a share of the steering bound at that speed (eq. 15 where
  it applies, :mod:`avctl.control.stability`); the bound shrinks and the understeer grows with
  speed, so the car slows down where the path asks for more;
* a steering-rate cap: following a curvature that changes along s takes
  ``d delta/dt = (dkappa/ds) v (L / (1 + (L kappa)^2) + K v^2)``, within a share of the actuator's rate.

A forward pass then limits acceleration and a backward pass deceleration, so the car slows down
*before* a bend; the planned speed is the smaller of the scenario's reference and that limit. In a
bend both passes keep inside the friction circle of the axle that carries the traction or the
braking (``a_x s <= sqrt(grip^2 - a_y^2)``, ``s`` from
:func:`~avctl.vehicle.params.axle_grip_share`, as the joint MPC's ellipse): a front-driven car's
front tyres carry all of the drive on 58 % of the weight. Measured on ``bench_limits.py`` with the
point-mass circle (``s = 1``): the pair accelerated out of the general run's bends at mu 0.6 and
0.5 into the front tyres' limit and ran wide (up to 1.7 m); with the axle's circle the pair's
largest errors over the grid fell 5-7 % (geometric mean), none rose by more than 10 %. The caps a
sampling planner checks its own candidates against stay on the point mass's circle
(:func:`avctl.control.factory.nominal_planner`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from avctl.road.scenario import Scenario
from avctl.settings.control import PlannerSettings
from avctl.vehicle.params import GRAVITY_MPS2

V_CAP_MPS = 70.0
"""Speed limit used where eq. 12 gives none (straight road, or a bank steeper than friction) [m/s]."""


@dataclass(frozen=True)
class SteeringDemand:
    """What the planner knows of the car's steering: the nominal car's geometry and limits."""

    wheelbase_m: float
    understeer_gradient_rad_s2_m: float
    """K of ``delta = L kappa + K a_y`` [rad / (m/s^2)] (:func:`avctl.control.stability.understeer_gradient`)."""
    bound_rad: Callable[[float], float]
    """The steering bound at a speed [rad] (the MPC's, which every lateral law obeys)."""
    rate_max_rad_s: float
    """The steering actuator's rate limit [rad/s]."""


SPEED_GRID_MPS = np.linspace(0.2, V_CAP_MPS, 350)
"""Speeds at which the steering caps are evaluated [m/s] (0.2 m/s apart)."""


def steering_speed_limit(
    kappa_abs: np.ndarray, dkappa_ds_abs: np.ndarray, steering: SteeringDemand, settings: PlannerSettings
) -> np.ndarray:
    """The largest speed at each station whose steady-state steering and steering rate stay within
    their shares of the bound and of the actuator's rate (see the module doc) [m/s]."""
    v = SPEED_GRID_MPS[None, :]
    bound = np.array([steering.bound_rad(float(x)) for x in SPEED_GRID_MPS])[None, :]
    k, dk = kappa_abs[:, None], dkappa_ds_abs[:, None]
    wheelbase, ku = steering.wheelbase_m, max(steering.understeer_gradient_rad_s2_m, 0.0)
    steer = np.arctan(wheelbase * k) + ku * v**2 * k
    rate = dk * v * (wheelbase / (1.0 + (wheelbase * k) ** 2) + ku * v**2)
    rate_max = settings.steer_rate_utilisation * steering.rate_max_rad_s
    ok = (steer <= settings.steer_utilisation * bound) & (rate <= rate_max)
    # The first infeasible speed ends the feasible range (the demands grow with speed).
    first_bad = np.where(ok.all(axis=1), ok.shape[1], np.argmin(ok, axis=1))
    v_ok = np.where(first_bad > 0, SPEED_GRID_MPS[np.maximum(first_bad - 1, 0)], 0.0)
    return np.where(first_bad >= ok.shape[1], V_CAP_MPS, np.maximum(v_ok, settings.min_speed_mps))


def running_max(x: np.ndarray, window: int) -> np.ndarray:
    """The largest value within ``window // 2`` samples either side, the ends mirrored (as
    scipy.ndimage's ``maximum_filter1d``, whose import alone costs a start 0.1-0.3 s)."""
    half = window // 2
    padded = np.pad(x, half, mode="symmetric")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(axis=1)


def curvature_speed_limit(kappa: np.ndarray, mu: np.ndarray, bank_rad: np.ndarray) -> np.ndarray:
    """Eq. 12 at each point [m/s]; ``bank_rad`` positive slopes down to the left of the car.

    A left turn (kappa > 0) is helped by a road sloping down to the left, so the bank that enters
    eq. 12 is ``bank * sign(kappa)``.
    """
    kappa = np.asarray(kappa, dtype=float)
    tan_phi = np.tan(np.asarray(bank_rad, dtype=float)) * np.sign(kappa)
    num = tan_phi + mu
    den = 1.0 - mu * tan_phi
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # kappa -> 0: no limit
        v2 = GRAVITY_MPS2 / np.abs(kappa) * num / den
    v = np.where((den > 0) & (v2 > 0), np.sqrt(np.abs(v2)), np.where(den <= 0, V_CAP_MPS, 0.0))
    return np.minimum(np.nan_to_num(v, nan=V_CAP_MPS, posinf=V_CAP_MPS), V_CAP_MPS)


ACCEL_FLOOR_MPS2 = 0.2
"""Least acceleration/deceleration the friction circle leaves the passes, so they never stall [m/s^2]."""


def limit_accelerations(
    s: np.ndarray,
    v: np.ndarray,
    accel: float,
    decel: float,
    kappa: np.ndarray | None = None,
    grip: np.ndarray | None = None,
    grip_share: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray:
    """Forward pass with ``v[i+1]^2 <= v[i]^2 + 2 a ds``, backward with the deceleration.

    With ``kappa`` and ``grip`` (the usable ``mu g`` [m/s^2] at each station) the longitudinal
    acceleration is also held inside the friction circle, ``a_x <= sqrt(grip^2 - (v^2 kappa)^2)``:
    no full throttle or full braking in a bend (a front-driven car would push wide). ``grip_share``:
    what driving and braking take of the most loaded axle's grip per m/s^2, against a turn's
    share (:func:`~avctl.vehicle.params.axle_grip_share`): the circle is that much narrower in
    ``a_x``.
    """
    v = np.array(v, dtype=float)
    s = np.asarray(s, dtype=float)
    if kappa is None or grip is None:
        kappa, grip = np.zeros_like(v), np.full_like(v, np.inf)
    _passes(
        s,
        v,
        float(accel),
        float(decel),
        np.abs(np.asarray(kappa, dtype=float)),
        np.asarray(grip, dtype=float) * np.ones_like(v),
        float(grip_share[0]),
        float(grip_share[1]),
    )
    return v


@njit(cache=True)
def _passes(s, v, accel, decel, kappa, grip, drive_share, brake_share):  # type: ignore[no-untyped-def]
    """The two passes of :func:`limit_accelerations`, in place."""
    n = v.shape[0]
    for i in range(n - 1):
        room = math.sqrt(max(grip[i] ** 2 - (v[i] ** 2 * kappa[i]) ** 2, 0.0))
        a = min(max(room / drive_share, ACCEL_FLOOR_MPS2), accel)
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2.0 * a * (s[i + 1] - s[i])))
    for i in range(n - 2, -1, -1):
        room = math.sqrt(max(grip[i + 1] ** 2 - (v[i + 1] ** 2 * kappa[i + 1]) ** 2, 0.0))
        d = min(max(room / brake_share, ACCEL_FLOOR_MPS2), decel)
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * d * (s[i + 1] - s[i])))


class SpeedPlanner:
    """The planned speed along a scenario's path."""

    def __init__(
        self,
        scenario: Scenario,
        settings: PlannerSettings | None = None,
        mu: float = 1.0,
        steering: SteeringDemand | None = None,
        ds: float = 0.5,
        grip_share: tuple[float, float] = (1.0, 1.0),
    ) -> None:
        """``mu``: the friction the controller assumes; ``steering``: the nominal car's steering
        (None: no steering caps)."""
        self.settings = settings or PlannerSettings()
        self.grip_share = grip_share
        self.scenario = scenario
        path = scenario.path
        self.s = np.linspace(0.0, path.length_m, max(2, int(path.length_m / ds) + 1))
        self._s_list = self.s.tolist()
        self._per_m = (self.s.size - 1) / self.s[-1] if self.s[-1] > 0 else 0.0  # stations per metre
        # The curvature limit uses the largest |kappa| within one station either side, so a sharp
        # bend between two stations is not missed.
        window = 2 * max(1, round(ds / path.ds)) + 1
        kappa_abs = np.interp(self.s, path.s, running_max(np.abs(path.curvature), window))
        self._kappa = kappa_abs * np.where(path.curvature_at(self.s) < 0, -1.0, 1.0)
        # The caps that do not depend on the friction: lateral acceleration, steering, signs.
        with np.errstate(divide="ignore", over="ignore"):  # straight (kappa -> 0): no limit
            other = np.minimum(V_CAP_MPS, np.sqrt(self.settings.lateral_accel_max_mps2 / kappa_abs))
        if steering is not None:
            dkappa = np.abs(np.gradient(path.curvature, path.s))
            dkappa_abs = np.interp(self.s, path.s, running_max(dkappa, window))
            other = np.minimum(other, steering_speed_limit(kappa_abs, dkappa_abs, steering, self.settings))
        self._other_limit = other
        # A reference given along the road (speed limits, a stop at the goal) goes through the same
        # passes, so the car slows down before a lower limit rather than at it; it is not read
        # ahead (the preview is for the pedal lags in bends: it would stop the car short of a stop).
        self._reference = None
        if scenario.speed_along == "s":
            # A car that starts faster than its reference brings it down at the planned deceleration
            # (behind the start the initial speed: the passes' acceleration limit would otherwise
            # carry a lower reference from behind the car up to it).
            x0, y0, _ = scenario.initial_pose()
            s0 = path.project(x0, y0).s_m
            ds_ahead = np.maximum(self.s - s0, 0.0)
            slowing = np.sqrt(np.maximum(scenario.v0**2 - 2 * self.settings.decel_max_mps2 * ds_ahead, 0.0))
            self._reference = np.maximum(scenario.speed_mps(self.s), slowing)
        self._bank = scenario.bank_rad(self.s)
        self.replan(mu)

    def replan(self, mu: float) -> None:
        """Plan for a road of friction ``mu`` (eq. 12 and the friction circle of the passes)."""
        self.mu = mu
        mu_used = np.full_like(self.s, mu * self.settings.friction_utilisation)
        limit = np.minimum(curvature_speed_limit(self._kappa, mu_used, self._bank), self._other_limit)
        passes = (self.settings.accel_max_mps2, self.settings.decel_max_mps2, self._kappa, mu_used * GRAVITY_MPS2,
                  self.grip_share)  # fmt: skip
        self.v_road = limit_accelerations(self.s, limit, *passes)
        # The same braked into before each bend, but left at whatever acceleration the friction
        # circle allows: the cap a planner that samples its own accelerations checks against.
        self.v_corner = limit_accelerations(self.s, limit, math.inf, *passes[1:])
        self.v_limit = self.v_road
        if self._reference is not None:
            self.v_limit = limit_accelerations(self.s, np.minimum(self.v_road, self._reference), *passes)

    def limit(self, s: float) -> float:
        """The planner's cap at arc length ``s`` [m/s]."""
        return self._at(s, self.v_limit)

    def _at(self, s: float, values: np.ndarray) -> float:
        """``np.interp(s, self.s, values)`` for one ``s`` on the planner's even grid, by its index
        (np.interp's own overhead is most of a scalar lookup: three of them a call of
        :meth:`speed`, three calls a step)."""
        x = s * self._per_m
        last = values.shape[0] - 1
        if not x > 0.0:
            return float(values[0])
        if x >= last:
            return float(values[last])
        k = int(x)
        lo = values[k]
        return float(lo + (x - k) * (values[k + 1] - lo))

    def cap_to_arrive(self, s0: float, s1: float, duration_s: float) -> float:
        """The speed cap ``c`` with which driving the plan ``min(v_limit, c)`` from ``s0`` to
        ``s1`` takes ``duration_s`` [m/s]; ``inf`` when even the uncapped plan takes that long
        (the cap would only make the car later). Exact on the planner's grid: with the cells'
        speeds sorted, the time ``T(c) = sum w_i / min(v_i, c)`` is piecewise ``a + b / c``."""
        i0, i1 = np.searchsorted(self.s, [s0, s1])
        if i1 <= i0 or duration_s <= 0.0:
            return math.inf
        edges = np.concatenate([[s0], self.s[i0:i1], [s1]])
        w = np.diff(edges)
        v = np.maximum(np.interp(0.5 * (edges[:-1] + edges[1:]), self.s, self.v_limit), self.settings.min_speed_mps)
        order = np.argsort(v)
        v, w = v[order], w[order]
        slow = np.concatenate([[0.0], np.cumsum(w / v)])  # the time of the cells below each speed
        rest = np.concatenate([np.cumsum(w[::-1])[::-1], [0.0]])  # the length of those at or above
        if slow[-1] >= duration_s:
            return math.inf
        # T at each breakpoint c = v_j falls with j; find the last j with T(v_j) >= duration.
        t_at = slow[:-1] + rest[:-1] / v
        j = int(np.searchsorted(-t_at, -duration_s, side="right")) - 1
        if j < 0:  # slower than the slowest cell everywhere
            return float(rest[0] / duration_s)
        # Between v_j and v_j+1 cells 0..j drive their own speed, the rest the cap.
        return float(rest[j + 1] / max(duration_s - slow[j + 1], 1e-9))

    def speed(self, t: float, s: float) -> float:
        """The planned speed at time ``t`` for a car at ``s``: the scenario's reference, capped by
        the planner's limit over the preview distance ahead when enabled [m/s]. A reference along s
        is already inside the limit (through the passes), so it too is approached smoothly."""
        v = self.scenario.reference_speed(t, s)
        if not self.settings.enabled:
            return v
        if self._reference is not None:  # along s: with the slowing from a start above it
            v = self._at(s, self._reference)
        ahead = s + self.settings.preview_s * v
        # np.searchsorted's left side, by bisection on a list (a scalar lookup's numpy overhead).
        window = self.v_road[bisect.bisect_left(self._s_list, s) : bisect.bisect_left(self._s_list, ahead) + 1]
        road = min(self._at(ahead, self.v_road), float(window.min()) if window.size else math.inf)
        return min(v, self.limit(s), road)
