"""A scalar quantity given along time or arc length: constant, or piecewise linear in knots."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from avctl.errors import ScenarioError


@dataclass(frozen=True, eq=False)
class Profile:
    """Piecewise-linear ``value(q)``, held constant beyond the first and last knots."""

    knots: np.ndarray
    values: np.ndarray
    name: str = "profile"
    _knot_list: list[float] = field(init=False, repr=False)
    _value_list: list[float] = field(init=False, repr=False)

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
        # Python floats for the scalar lookups of the loop (np.interp's overhead is most of one).
        object.__setattr__(self, "_knot_list", knots.tolist())
        object.__setattr__(self, "_value_list", values.tolist())

    @staticmethod
    def constant(value: float, name: str = "profile") -> Profile:
        return Profile(np.array([0.0]), np.array([float(value)]), name)

    def __call__(self, q: np.ndarray | float) -> np.ndarray:
        constant = len(self._knot_list) == 1
        if isinstance(q, float):  # the loop's case, first
            if constant:
                return self.values[0]
            if math.isfinite(q):
                return self._scalar(q)  # type: ignore[return-value]
        if constant:
            return np.full(np.shape(q), self.values[0]) if np.ndim(q) else self.values[0]
        return np.interp(q, self.knots, self.values)

    def _scalar(self, q: float) -> float:
        """``np.interp`` at one point, by the same formula."""
        knots, values = self._knot_list, self._value_list
        j = bisect.bisect_right(knots, q) - 1
        if j < 0:
            return values[0]
        if j >= len(knots) - 1:
            return values[-1]
        if q == knots[j]:
            return values[j]
        slope = (values[j + 1] - values[j]) / (knots[j + 1] - knots[j])
        return slope * (q - knots[j]) + values[j]
