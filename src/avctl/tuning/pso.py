"""Particle swarm optimisers: the paper's improved PSO (eq. 17-19) and a standard PSO.

Both minimise an objective that takes the whole swarm at once, ``cost(X) -> (n_particles,)`` for
positions ``X`` of shape ``(n_particles, n_dims)``, inside box bounds. Particles that leave the box
are put back on its face and lose the velocity component that took them out (an absorbing wall).
Velocities are clamped to ``velocity_clamp`` times the box's range per dimension. ``Pb_i`` is each
particle's own best so far, ``Gb`` the swarm's (PAPER.md: the paper's "local best in a single
generation" is not the standard meaning).

Improved PSO (eq. 18-19): the inertia decays as ``w = w_min + exp(w_max - lambda1 (w_max + w_min)
g / G) / lambda2``; the accelerations move by ``(alpha, beta)`` each generation by stage of g / G.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from avctl.config import check_nonnegative, check_positive

Objective = Callable[[np.ndarray], np.ndarray]

# Eq. 19's stages: (upper bound of g / G, alpha, beta).
EQ19_DESIGN_GENERATIONS = 25
"""Table II's G, for which eq. 19's per-generation steps were written."""
EQ19_STAGES = ((0.30, 0.085, -0.0425), (0.60, 0.045, -0.09), (0.85, -0.025, 0.05), (1.0, -0.0025, 0.0025))


@dataclass(frozen=True)
class PSOSettings:
    """Swarm settings; defaults from Table II and [code]."""

    n_particles: int = 20
    """Swarm size. [code]."""
    generations: int = 25
    """Number of generations G. Table II."""
    w_max: float = 1.0
    """Largest inertia weight. Table II."""
    w_min: float = 0.1
    """Smallest inertia weight. Table II."""
    lambda1: float = 30.0
    """Eq. 18's decay rate. [code]'s 30 (Table II prints 3; see the tuning benchmark for why)."""
    lambda2: float = 3.0
    """Eq. 18's divisor. [code]'s 3 (Table II prints 30)."""
    c1: float = 2.2
    """Initial cognitive acceleration. Table II."""
    c2: float = 2.2
    """Initial social acceleration. Table II."""
    velocity_clamp: float = 0.2
    """Largest speed per generation, as a share of each dimension's range. [code]."""
    standard_w: float = 0.7298
    """Standard PSO's constant inertia (Clerc-Kennedy constriction)."""
    standard_c: float = 1.49618
    """Standard PSO's constant accelerations (Clerc-Kennedy constriction)."""

    def __post_init__(self) -> None:
        check_positive(self, "n_particles", "generations", "w_max", "lambda1", "lambda2", "velocity_clamp")
        check_nonnegative(self, "w_min", "c1", "c2", "standard_w", "standard_c")


@dataclass
class PSOResult:
    """The best position and cost, and the per-generation history."""

    best_x: np.ndarray
    best_cost: float
    best_history: list[float] = field(default_factory=list)
    """Best cost after each generation (index 0: the initial swarm)."""
    mean_history: list[float] = field(default_factory=list)
    """Mean cost of the swarm at each generation."""
    evaluations: int = 0


def inertia_weight(g: int, generations: int, s: PSOSettings) -> float:
    """Eq. 18."""
    return s.w_min + float(np.exp(s.w_max - s.lambda1 * (s.w_max + s.w_min) * g / generations)) / s.lambda2


def acceleration_steps(g: int, generations: int) -> tuple[float, float]:
    """Eq. 19's (alpha, beta) at generation ``g``."""
    frac = g / generations
    for upper, alpha, beta in EQ19_STAGES:
        if frac <= upper:
            return alpha, beta
    return EQ19_STAGES[-1][1:]


def _check_bounds(bounds: np.ndarray) -> np.ndarray:
    bounds = np.asarray(bounds, dtype=float)
    if bounds.ndim != 2 or bounds.shape[1] != 2 or np.any(bounds[:, 1] <= bounds[:, 0]):
        raise ValueError("bounds must be an (n_dims, 2) array of [low, high] with low < high")
    return bounds


def minimize(
    objective: Objective,
    bounds: np.ndarray,
    rng: np.random.Generator,
    settings: PSOSettings | None = None,
    variant: str = "improved",
    callback: Callable[[int, PSOResult], None] | None = None,
) -> PSOResult:
    """Minimise ``objective`` over the box ``bounds`` with the improved or the standard PSO."""
    s = settings or PSOSettings()
    bounds = _check_bounds(bounds)
    if variant not in ("improved", "standard"):
        raise ValueError(f"variant must be 'improved' or 'standard', got {variant!r}")
    lo, hi = bounds[:, 0], bounds[:, 1]
    n, d = s.n_particles, bounds.shape[0]
    v_max = s.velocity_clamp * (hi - lo)
    x = lo + rng.random((n, d)) * (hi - lo)
    v = (rng.random((n, d)) * 2 - 1) * v_max
    cost = np.asarray(objective(x), dtype=float)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    pbest, pcost = x.copy(), cost.copy()
    g_idx = int(np.argmin(pcost))
    result = PSOResult(pbest[g_idx].copy(), float(pcost[g_idx]), [float(pcost[g_idx])], [float(np.mean(cost))], n)
    c1, c2 = s.c1, s.c2
    for g in range(1, s.generations + 1):
        if variant == "improved":
            w = inertia_weight(g - 1, s.generations, s)
        else:
            w, c1, c2 = s.standard_w, s.standard_c, s.standard_c
        r1, r2 = rng.random((n, d)), rng.random((n, d))
        v = w * v + c1 * r1 * (pbest - x) + c2 * r2 * (result.best_x - x)  # eq. 17
        v = np.clip(v, -v_max, v_max)
        x = x + v
        out = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        v[out] = 0.0
        cost = np.asarray(objective(x), dtype=float)
        cost = np.where(np.isfinite(cost), cost, np.inf)
        result.evaluations += n
        better = cost < pcost
        pbest[better], pcost[better] = x[better], cost[better]
        g_idx = int(np.argmin(pcost))
        if pcost[g_idx] < result.best_cost:
            result.best_x, result.best_cost = pbest[g_idx].copy(), float(pcost[g_idx])
        result.best_history.append(result.best_cost)
        finite = cost[np.isfinite(cost)]
        result.mean_history.append(float(np.mean(finite)) if finite.size else float("inf"))
        if variant == "improved":
            # Eq. 19's steps are per generation for Table II's G = 25; for another G we scale them by
            # 25 / G so that c1 and c2 follow the same course over g / G (exactly eq. 19 at G = 25).
            alpha, beta = acceleration_steps(g, s.generations)
            scale = EQ19_DESIGN_GENERATIONS / s.generations
            c1, c2 = max(c1 + alpha * scale, 0.0), max(c2 + beta * scale, 0.0)
        if callback is not None:
            callback(g, result)
    return result


class ImprovedPSO:
    """The paper's improved PSO (eq. 17-19, Table II settings by default)."""

    variant = "improved"

    def __init__(self, settings: PSOSettings | None = None) -> None:
        self.settings = settings or PSOSettings()

    def minimize(
        self,
        objective: Objective,
        bounds: np.ndarray,
        rng: np.random.Generator,
        callback: Callable[[int, PSOResult], None] | None = None,
    ) -> PSOResult:
        return minimize(objective, bounds, rng, self.settings, self.variant, callback)


class StandardPSO(ImprovedPSO):
    """A standard PSO with constant w, c1, c2 (Clerc-Kennedy constriction values)."""

    variant = "standard"
