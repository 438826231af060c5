"""The vehicle models of CommonRoad's feasibility test, their right-hand sides compiled (:func:`checker_dynamics`).

The checker's feasibility test (``commonroad_dc.feasibility``) reconstructs each step's input by
SLSQP, every trial input integrated by ``odeint`` on the declared model (vehiclemodels' single-track
``ST`` or kinematic single-track ``KS``): some 35 integrations a step, 50 right-hand sides each. In
Python the right-hand side is two thirds of the verdict's time (5 us a call). Here it is compiled:
the same arithmetic in the same order (numba compiles Python's operators as IEEE operations and does
not reorder them), and each ``**`` by the C library's ``pow``, which is what CPython's float power
calls (``x * x`` differs from it in the last bit for about 1 square in 3,000, and LLVM turns a
``pow`` by a constant 2 into ``x * x``: the exponent is therefore an argument). Everything else is
the checker's own class: its SLSQP, odeint, bounds, friction circle and criteria. Its answers are
unchanged: the right-hand sides are equal bit for bit on random states of every branch, and the
verdicts equal ``valid_solution``'s on every development file and on the fuzzed files
(tests/test_checker_models.py, tests/test_commonroad_solutions.py, tests/test_fuzz_pipeline.py).
The input bounds, which the checker builds anew at every integration, are built once.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numba import njit, types

_pow: Any = types.ExternalFunction("pow", types.float64(types.float64, types.float64))
"""The C library's ``pow``, as CPython's ``float.__pow__`` calls it for finite operands."""

G = 9.81
"""[m/s^2], as in vehiclemodels' ST model."""

# The parameter vector's slots (vehiclemodels' names): the two models share the constraints' part.
(MU, C_S, A, B, H_S, M, I_Z, STEER_MIN, STEER_MAX, STEER_V_MIN, STEER_V_MAX, V_SWITCH, A_MAX, V_MIN, V_MAX,
 TWO) = range(16)  # fmt: skip


@njit(cache=True)
def _steering(angle: float, rate: float, p: np.ndarray) -> float:
    """vehiclemodels' ``steering_constraints``."""
    if (angle <= p[STEER_MIN] and rate <= 0) or (angle >= p[STEER_MAX] and rate >= 0):
        return 0.0
    if rate <= p[STEER_V_MIN]:
        return p[STEER_V_MIN]
    if rate >= p[STEER_V_MAX]:
        return p[STEER_V_MAX]
    return rate


@njit(cache=True)
def _acceleration(velocity: float, acceleration: float, p: np.ndarray) -> float:
    """vehiclemodels' ``acceleration_constraints``."""
    pos_limit = p[A_MAX] * p[V_SWITCH] / velocity if velocity > p[V_SWITCH] else p[A_MAX]
    if (velocity <= p[V_MIN] and acceleration <= 0) or (velocity >= p[V_MAX] and acceleration >= 0):
        return 0.0
    if acceleration <= -p[A_MAX]:
        return -p[A_MAX]
    if acceleration >= pos_limit:
        return pos_limit
    return acceleration


@njit(cache=True)
def ks_rhs(x: np.ndarray, u_init: np.ndarray, p: np.ndarray) -> np.ndarray:
    """vehiclemodels' ``vehicle_dynamics_ks`` (reference point: the rear axle)."""
    u0 = _steering(x[2], u_init[0], p)
    u1 = _acceleration(x[3], u_init[1], p)
    wheelbase = p[A] + p[B]
    return np.array([x[3] * math.cos(x[4]), x[3] * math.sin(x[4]), u0, u1, x[3] / wheelbase * math.tan(x[2])])


@njit(cache=True)
def st_rhs(x: np.ndarray, u_init: np.ndarray, p: np.ndarray) -> np.ndarray:
    """vehiclemodels' ``vehicle_dynamics_st`` (reference point: the centre of mass), below 0.1 m/s
    its kinematic model at the centre of mass (``vehicle_dynamics_ks_cog``) and the slip's rates."""
    g, two = G, p[TWO]
    mu, c_sf, c_sr, lf, lr, h, m, inertia = p[MU], p[C_S], p[C_S], p[A], p[B], p[H_S], p[M], p[I_Z]
    u0 = _steering(x[2], u_init[0], p)
    u1 = _acceleration(x[3], u_init[1], p)
    f = np.empty(7)
    if abs(x[3]) < 0.1:
        lwb = p[A] + p[B]
        beta = math.atan(math.tan(x[2]) * p[B] / lwb)
        f[0] = x[3] * math.cos(beta + x[4])
        f[1] = x[3] * math.sin(beta + x[4])
        f[2] = u0
        f[3] = u1
        f[4] = x[3] * math.cos(beta) * math.tan(x[2]) / lwb
        d_beta = (p[B] * u0) / (lwb * _pow(math.cos(x[2]), two) *
                                (1 + _pow(_pow(math.tan(x[2]), two) * p[B] / lwb, two)))  # fmt: skip
        f[5] = 1 / lwb * (u1 * math.cos(x[6]) * math.tan(x[2]) -
                          x[3] * math.sin(x[6]) * d_beta * math.tan(x[2]) +
                          x[3] * math.cos(x[6]) * u0 / _pow(math.cos(x[2]), two))  # fmt: skip
        f[6] = d_beta
        return f
    f[0] = x[3] * math.cos(x[6] + x[4])
    f[1] = x[3] * math.sin(x[6] + x[4])
    f[2] = u0
    f[3] = u1
    f[4] = x[5]
    f[5] = (-mu * m / (x[3] * inertia * (lr + lf)) * (
            _pow(lf, two) * c_sf * (g * lr - u1 * h) + _pow(lr, two) * c_sr * (g * lf + u1 * h)) * x[5]
            + mu * m / (inertia * (lr + lf)) * (lr * c_sr * (g * lf + u1 * h) - lf * c_sf * (g * lr - u1 * h)) * x[6]
            + mu * m / (inertia * (lr + lf)) * lf * c_sf * (g * lr - u1 * h) * x[2])  # fmt: skip
    f[6] = ((mu / (_pow(x[3], two) * (lr + lf)) * (c_sr * (g * lf + u1 * h) * lr - c_sf * (g * lr - u1 * h) * lf) - 1)
            * x[5]
            - mu / (x[3] * (lr + lf)) * (c_sr * (g * lf + u1 * h) + c_sf * (g * lr - u1 * h)) * x[6]
            + mu / (x[3] * (lr + lf)) * (c_sf * (g * lr - u1 * h)) * x[2])  # fmt: skip
    return f


def parameter_vector(parameters: Any) -> np.ndarray | None:
    """The slots above from a vehiclemodels parameter set (``C_S`` as the ST model derives it), or
    None where one is missing (vehiclemodels' truck has no tyre parameters: the checker's own model
    fails on it, as it should)."""
    tire, steer, lon = parameters.tire, parameters.steering, parameters.longitudinal
    values = [tire.p_dy1, tire.p_ky1, parameters.a, parameters.b, parameters.h_s, parameters.m, parameters.I_z,
              steer.min, steer.max, steer.v_min, steer.v_max, lon.v_switch, lon.a_max, lon.v_min,
              lon.v_max]  # fmt: skip
    if any(v is None for v in values):
        return None
    values[C_S] = -tire.p_ky1 / tire.p_dy1
    return np.array([*values, 2.0], dtype=np.float64)


def _floats(v: Any) -> np.ndarray:
    return v if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=np.float64)


def checker_dynamics(vehicle_model: Any, vehicle_type: Any) -> Any:
    """The checker's own dynamics object of ``VehicleDynamics.from_model(vehicle_model,
    vehicle_type)``, for ST and KS with the compiled right-hand side and bounds built once (see the
    module doc); other models, and vehicles missing a parameter, as they are."""
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    own = VehicleDynamics.from_model(vehicle_model, vehicle_type)
    p = parameter_vector(own.parameters) if type(own).__name__ in _RHS else None
    return own if p is None else _compiled(type(own).__name__)(vehicle_type, p)


_RHS = {"SingleTrackDynamics": (st_rhs, 7), "KinematicSingleTrackDynamics": (ks_rhs, 5)}
"""The compiled right-hand side of each of the checker's model classes, and its state's size."""


@functools.cache
def _compiled(name: str) -> Any:
    """The checker's model class ``name`` with the compiled right-hand side (one class a model)."""
    from commonroad_dc.feasibility import vehicle_dynamics

    base, (rhs, size) = getattr(vehicle_dynamics, name), _RHS[name]

    class Compiled(base):  # type: ignore[misc, valid-type]
        def __init__(self, vehicle_type: Any, p: np.ndarray) -> None:
            super().__init__(vehicle_type)
            self._p, self._bounds = p, super().input_bounds

        @property
        def input_bounds(self) -> Any:  # the checker's, built once: it builds them at every integration
            return self._bounds

        def dynamics(self, t: float, x: Any, u: Any) -> Any:
            if len(x) != size or len(u) != 2:  # not the model's: the checker's own says how it fails
                return super().dynamics(t, x, u)
            return rhs(_floats(x), _floats(u), self._p)

    Compiled.__name__ = Compiled.__qualname__ = f"Compiled{name}"
    return Compiled
