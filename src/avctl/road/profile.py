"""A scalar quantity given along time or arc length: constant, or piecewise linear in knots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avctl.errors import ScenarioError


@dataclass(frozen=True, eq=False)
class Profile:
    """Piecewise-linear ``value(q)``, held constant beyond the first and last knots."""

    knots: np.ndarray
    values: np.ndarray
    name: str = "profile"

    def __post_init__(self) -> None:
        knots = np.atleast_1d(np.asarray(self.knots, dtype=float))
        values = np.atleast_1d(np.asarray(self.values, dtype=float))
        if knots.shape != values.shape or knots.ndim != 1:
            raise ScenarioError(f"{self.name}: {knots.size} knots but {values.size} values")
        if knots.size == 0:
            raise ScenarioError(f"{self.name}: no values")
        if not (np.all(np.isfinite(knots)) and np.all(np.isfinite(values))):
            raise ScenarioError(f"{self.name}: values must be finite (no NaN or infinity)")
        if knots.size > 1 and np.any(np.diff(knots) <= 0):
            i = int(np.argmax(np.diff(knots) <= 0))
            raise ScenarioError(f"{self.name}: knots must increase strictly (knot {i + 1} = {knots[i + 1]:g})")
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "values", values)

    @staticmethod
    def constant(value: float, name: str = "profile") -> Profile:
        return Profile(np.array([0.0]), np.array([float(value)]), name)

    def __call__(self, q: np.ndarray | float) -> np.ndarray:
        if self.knots.size == 1:
            return np.full(np.shape(q), self.values[0]) if np.ndim(q) else self.values[0]
        return np.interp(q, self.knots, self.values)
