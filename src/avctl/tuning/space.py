"""What ``avctl tune`` searches: settings, each with its range and scale.

``--param mpc.q_lateral=1e-2:1e2:log`` tunes ``mpc.q_lateral`` between 0.01 and 100 on a log scale;
the scale is ``lin`` (the default), ``log`` or ``int`` (whole numbers, as for a horizon). The
optimisers search the unit cube: coordinate ``u`` in [0, 1] is ``lo + u (hi - lo)`` on a linear
scale, ``lo (hi / lo)^u`` on a log one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from avctl.config import dumps_toml
from avctl.errors import ConfigError

SCALES = ("lin", "log", "int")


@dataclass(frozen=True)
class Param:
    key: str
    """The setting, as for ``--set`` (``section.key``)."""
    low: float
    high: float
    scale: str = "lin"

    def value(self, u: float) -> float | int:
        """The setting's value at unit coordinate ``u``."""
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "log":
            return self.low * (self.high / self.low) ** u
        v = self.low + u * (self.high - self.low)
        return int(round(v)) if self.scale == "int" else v

    def unit(self, value: float) -> float:
        """The unit coordinate of ``value`` (clipped to the range)."""
        value = min(max(float(value), self.low), self.high)
        if self.scale == "log":
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)


def parse_param(text: str) -> Param:
    """``section.key=LOW:HIGH[:SCALE]``; every problem a one-line ConfigError."""
    key, sep, spec = text.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not sep or len(parts) not in (2, 3) or key.count(".") < 1 or not all(key.split(".")):
        raise ConfigError(f"--param {text!r}: expected section.key=LOW:HIGH[:lin|log|int]")
    scale = parts[2].strip() if len(parts) == 3 else "lin"
    if scale not in SCALES:
        raise ConfigError(f"--param {text!r}: the scale must be one of {', '.join(SCALES)}, got {scale!r}")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"--param {text!r}: LOW and HIGH must be numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError(f"--param {text!r}: needs finite LOW < HIGH")
    if scale == "log" and low <= 0:
        raise ConfigError(f"--param {text!r}: a log scale needs LOW > 0")
    return Param(key, low, high, scale)


@dataclass(frozen=True)
class Space:
    params: tuple[Param, ...]

    def __post_init__(self) -> None:
        keys = [p.key for p in self.params]
        if not keys:
            raise ConfigError("avctl tune: no --param to tune")
        dup = next((k for k in keys if keys.count(k) > 1), None)
        if dup:
            raise ConfigError(f"--param {dup}: given twice")

    @property
    def dims(self) -> int:
        return len(self.params)

    def values(self, u: Sequence[float]) -> dict[str, float | int]:
        """The settings at unit point ``u``."""
        return {p.key: p.value(x) for p, x in zip(self.params, u, strict=True)}

    def unit(self, values: dict[str, Any]) -> np.ndarray:
        return np.array([p.unit(values[p.key]) for p in self.params])

    def overrides(self, values: dict[str, Any]) -> tuple[str, ...]:
        """The ``--set`` overrides of a candidate (floats exact: a candidate is its text)."""
        return tuple(f"{k}={v!r}" for k, v in values.items())


def as_toml(values: dict[str, Any], header: str = "") -> str:
    """A run-config file of the settings (``section.key`` -> ``[section] key``)."""
    nested: dict[str, Any] = {}
    for key, value in values.items():
        *sections, name = key.split(".")
        node = nested
        for s in sections:
            node = node.setdefault(s, {})
        node[name] = value
    return header + dumps_toml(nested)
