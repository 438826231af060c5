"""What ``avctl tune`` minimises: a weighted sum of run metrics, each aggregated over the cases.

``--objective "lateral_max_abs_m@worst + 0.1*speed_mse_mps2@mean"``: a term is
``[WEIGHT*]METRIC[@AGG]``, with ``AGG`` one of ``mean`` (the default), ``worst`` (the largest),
``median``, ``gmean`` (the geometric mean: each case's relative change counts alike, as for
costs that span decades, TR1's 0.1 to 20), ``qNN`` (the NN-th percentile, ``q90``) or
``ratio``: the largest, over the cases, of the run's value over the defaults' on the same case
(1: no case worse than with the defaults; a guard against trading a few cases for the others).
``METRIC`` is any numeric metric of a run (docs/results.md) or one of :data:`DERIVED`. Every
metric is smaller-is-better; weights are non-negative.

A run that failed (its status not ``ok``: lost control, a QP failure, a crash) or that has no value
of the metric scores the metric's worst value, never an exception: 1 for the shares of
:data:`DERIVED`, and for any other metric :data:`FAIL_FACTOR` times the largest value the defaults'
ok runs took on the training set (:meth:`Objective.calibrate`), so that one failure outweighs any
run that finishes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from avctl.errors import ConfigError

DERIVED = {
    "failed": "1 for a run whose status is not ok",
    "invalid": "1 for a CommonRoad solution the checker does not accept (1 - solution_valid)",
    "tr1": "a valid solution's TR1 cost (cost_tr1); an invalid one scores the worst, as it ranks nowhere",
}
FAIL_FACTOR = 10.0
"""A failed run's value of a metric: this times the largest the defaults took (see the module)."""
FAIL_FLOOR = 1.0
"""The worst value of a metric the defaults never gave a positive value of."""
RATIO_FLOOR = 1e-12
"""The least reference a ratio divides by (a metric the defaults held at 0)."""
_TERM = re.compile(r"^\s*(?:(?P<w>[0-9.eE+-]+)\s*\*\s*)?(?P<m>[A-Za-z_][A-Za-z0-9_]*)\s*(?:@\s*(?P<a>\w+))?\s*$")


@dataclass(frozen=True)
class Term:
    weight: float
    metric: str
    agg: str

    @property
    def label(self) -> str:
        w = "" if self.weight == 1.0 else f"{self.weight:g}*"
        return f"{w}{self.metric}@{self.agg}"

    def aggregate(self, values: np.ndarray, reference: np.ndarray | None = None) -> float:
        """The term's value over the cases (``reference``: the defaults' values, for ``ratio``)."""
        if values.size == 0:
            return math.nan
        if self.agg == "ratio":
            if reference is None or reference.shape != values.shape:
                raise ValueError("a ratio term needs the defaults' value of every case")
            return float(np.max(values / np.maximum(reference, RATIO_FLOOR)))
        if self.agg == "mean":
            return float(np.mean(values))
        if self.agg == "worst":
            return float(np.max(values))
        if self.agg == "median":
            return float(np.median(values))
        if self.agg == "gmean":
            return float(np.exp(np.mean(np.log(np.maximum(values, RATIO_FLOOR)))))
        return float(np.percentile(values, float(self.agg[1:])))


def _term(text: str, where: str) -> Term:
    m = _TERM.match(text)
    if not m:
        raise ConfigError(f"{where}: term {text.strip()!r}: expected [WEIGHT*]METRIC[@mean|worst|median|qNN]")
    try:
        weight = float(m["w"]) if m["w"] else 1.0
    except ValueError:
        raise ConfigError(f"{where}: term {text.strip()!r}: the weight is not a number") from None
    if not (math.isfinite(weight) and weight >= 0):
        raise ConfigError(f"{where}: term {text.strip()!r}: the weight must be finite and >= 0")
    agg = (m["a"] or "mean").lower()
    if agg not in ("mean", "worst", "median", "gmean", "ratio") and not re.fullmatch(r"q(\d{1,2}(\.\d+)?|100)", agg):
        raise ConfigError(
            f"{where}: term {text.strip()!r}: the aggregate must be mean, worst, median, gmean, qNN or ratio"
        )
    return Term(weight, m["m"], agg)


@dataclass
class Objective:
    """One scalar to minimise: a weighted sum of aggregated metrics."""

    terms: tuple[Term, ...]
    text: str
    worst: dict[str, float] = field(default_factory=dict)
    """Each metric's value for a failed run (:meth:`calibrate`)."""

    @property
    def metrics(self) -> list[str]:
        return [t.metric for t in self.terms]

    def calibrate(self, default_rows: Sequence[dict[str, Any]]) -> None:
        """Set each metric's failed-run value from the defaults' training rows."""
        for metric in self.metrics:
            if metric in ("failed", "invalid"):
                self.worst[metric] = 1.0
                continue
            ok = [v for r in default_rows if r.get("status") == "ok" and math.isfinite(v := _raw(r, metric))]
            largest = max(ok, default=0.0)
            self.worst[metric] = FAIL_FACTOR * largest if largest > 0 else FAIL_FLOOR

    def values(self, rows: Sequence[dict[str, Any]], metric: str) -> np.ndarray:
        """The metric's value in each run, a failed run's its worst."""
        worst = self.worst.get(metric, math.inf)
        return np.array([value_of(r, metric, worst) for r in rows], dtype=float)

    def _aggregate(self, t: Term, rows: Sequence[dict[str, Any]], defaults: Sequence[dict[str, Any]] | None) -> float:
        reference = None if defaults is None else self.values(defaults, t.metric)
        return t.aggregate(self.values(rows, t.metric), reference)

    def breakdown(
        self, rows: Sequence[dict[str, Any]], defaults: Sequence[dict[str, Any]] | None = None
    ) -> dict[str, float]:
        """Each term's aggregate (unweighted), by label; ``defaults``: the defaults' rows of the
        same cases (what a ratio term divides by)."""
        return {t.label: self._aggregate(t, rows, defaults) for t in self.terms}

    def score(self, rows: Sequence[dict[str, Any]], defaults: Sequence[dict[str, Any]] | None = None) -> float:
        return float(sum(t.weight * self._aggregate(t, rows, defaults) for t in self.terms))


def _raw(row: dict[str, Any], metric: str) -> float:
    if metric == "failed":
        return 0.0 if row.get("status") == "ok" else 1.0
    if metric == "invalid":
        v = row.get("solution_valid")
        return 1.0 - float(v) if isinstance(v, (int, float)) and math.isfinite(v) else math.nan
    if metric == "tr1" and row.get("solution_valid") != 1.0:
        return math.nan
    v = row.get("cost_tr1" if metric == "tr1" else metric)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def value_of(row: dict[str, Any], metric: str, worst: float) -> float:
    """A run's value of a metric; ``worst`` where the run failed or has none."""
    if metric == "failed":
        return _raw(row, metric)
    v = _raw(row, metric)
    return v if row.get("status") == "ok" and math.isfinite(v) else worst


def parse_objective(text: str) -> Objective:
    """``"TERM + TERM ..."``; a one-line ConfigError on any problem."""
    where = f"--objective {text!r}"
    parts = [p for p in text.split("+") if p.strip()] if text else []
    # A weight written 1e+2 was split at its sign: join it back to the term it belongs to.
    joined: list[str] = []
    for p in parts:
        if joined and re.search(r"[0-9.][eE]$", joined[-1].strip()):
            joined[-1] += "+" + p
        else:
            joined.append(p)
    if not joined:
        raise ConfigError(f"{where}: no term")
    return Objective(tuple(_term(p, where) for p in joined), text.strip())


def check_metrics(objectives: Iterable[Objective], rows: Sequence[dict[str, Any]]) -> None:
    """A metric no run of the defaults has (a typo) is a ConfigError, before any tuning."""
    known = set().union(*(r.keys() for r in rows)) | set(DERIVED)
    if any("cost_tr1" in r for r in rows):
        known.add("tr1")
    for objective in objectives:
        for metric in objective.metrics:
            if metric not in known:
                names = sorted(k for k in known if not k.startswith(("param.", "run_id", "seed")))
                close = [k for k in names if metric.split("_")[0] in k][:5]
                hint = f" (like: {', '.join(close)})" if close else ""
                raise ConfigError(f"--objective: no run has a metric {metric!r}{hint}; see docs/results.md")
