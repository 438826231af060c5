"""Re-planning in the loop: every ``planning.replan_s`` the planner plans from what the car
measures; a plan that fails never ends the run.

A planner that raises (or whose construction raised: :class:`UnbuiltPlanner`), overruns its
wall-clock budget (``planning.budget_s``: stopped by a timer
signal where the process can take one, else its late plan is dropped) or returns a plan that is no
plan: the run goes on with the last plan while it still covers the present, else brakes along its
path (:func:`avctl.planning.fallback.braking_plan`); each failure is a warning in ``run.log`` and
counted in the metrics (``plan_failures``), with the reason of the first (``plan_failure_first``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from avctl.planning.fallback import braking_plan
from avctl.planning.interfaces import Observation, Plan, Planner
from avctl.planning.lane import route_plan
from avctl.planning.prediction import Prediction
from avctl.road.scenario import Scenario
from avctl.vehicle.plant import Measurement

LOG = logging.getLogger("avctl.planning")


class PlanTimeout(Exception):
    """A planner ran past its budget."""


class UnbuiltPlanner:
    """Stands in for a planner whose construction raised: each plan raises that error again, so
    that the run goes on as for any failing planner (it brakes along the route) and says why."""

    def __init__(self, name: str, error: Exception) -> None:
        self.name = name
        self.why = f"could not be built ({type(error).__name__}: {' '.join(str(error).split())[:200]})"

    def reset(self) -> None:
        pass

    def plan(self, obs: Observation) -> Plan:
        raise RuntimeError(self.why)


@contextlib.contextmanager
def time_budget(seconds: float) -> Iterator[None]:
    """Raise :class:`PlanTimeout` in the code inside once ``seconds`` of wall time have passed
    (a real-time timer signal: the main thread of a Unix process only; elsewhere nothing)."""
    usable = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return

    def expire(signum: int, frame: Any) -> None:
        raise PlanTimeout

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


@dataclass(frozen=True)
class PlanRecord:
    """What the figures keep of one plan: when it was made, the trajectory chosen, the fan; and the
    road user that held it back (followed, stopped behind or given way to; -1: none)."""

    t_s: float
    x_m: np.ndarray
    y_m: np.ndarray
    kind: str
    note: str
    candidates: tuple[tuple[np.ndarray, np.ndarray], ...]
    held_by: int = -1
    widened: bool = False
    """The plan is within the car's own limits, not the comfort caps (``planning.widen``)."""


@dataclass
class Replanner:
    """The loop's planning: when to plan, within what budget, and what to drive when it fails."""

    planner: Planner
    scenario: Scenario
    prediction: Prediction
    every_steps: int
    budget_s: float
    horizon_s: float = 5.0
    step_s: float = 0.1
    plan: Plan | None = None
    times_ms: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    records: list[PlanRecord] = field(default_factory=list)
    fallbacks: int = 0

    def at(self, k: int, t: float, meas: Measurement) -> Plan | None:
        """The new plan at control step ``k`` (time ``t``), or None between plans."""
        if k % self.every_steps:
            return None
        obs = Observation(t, meas, self.scenario, self.prediction, self.plan)
        t0 = time.perf_counter()
        why = ""
        new: Plan | None = None
        try:
            # The first plan is not timed out: it compiles the planner's kernels (a timer signal
            # inside numba's compiler corrupts it).
            with time_budget(self.budget_s) if self.times_ms else contextlib.nullcontext():
                new = self.planner.plan(obs)
            why = _invalid(new, t)
        except PlanTimeout:
            why = f"overran its {self.budget_s:g} s budget"
        except Exception as exc:  # noqa: BLE001 - a user's planner may raise anything: the run goes on
            why = f"raised {type(exc).__name__}: {exc}"
        ms = (time.perf_counter() - t0) * 1e3
        if not why and ms > 1e3 * self.budget_s and self.times_ms:
            why = f"overran its {self.budget_s:g} s budget ({ms:.0f} ms): its late plan dropped"
        self.times_ms.append(ms)
        if why:
            new = self._instead(obs, t, why)
        assert new is not None
        if new.note:
            self.fallbacks += 1
        self.plan = new
        extra = new.extra if isinstance(new.extra, dict) else {}
        held, widened = int(extra.get("held_by", -1)), bool(extra.get("widened"))
        self.records.append(PlanRecord(t, new.x_m, new.y_m, new.kind, new.note, new.candidates, held, widened))
        return new

    def _instead(self, obs: Observation, t: float, why: str) -> Plan:
        """The plan to drive when the planner failed: the last one while it covers the next step,
        else a stop along its path (or the route's)."""
        self.failures.append(f"t = {t:.2f} s: the planner {why}")
        LOG.warning("planner failed at t = %.2f s: %s", t, why)
        last = self.plan
        if last is not None and last.covers(t + self.every_steps * self.step_s):
            return last
        base = last if last is not None else route_plan(self.scenario, obs, self.horizon_s, self.step_s)
        return braking_plan(base, obs, f"the planner {why}: braking", self.horizon_s, self.step_s)

    def metrics(self) -> dict[str, Any]:
        """The planning figures of a run (``plans``, ``plan_median_ms``, ``plan_p99_ms``,
        ``plan_failures``, ``plan_fallbacks``, ``plans_widened``)."""
        ms = np.array(self.times_ms[1:] or self.times_ms)  # the first plan compiles the kernels
        out: dict[str, Any] = {
            "planner": getattr(self.planner, "name", None) or type(self.planner).__name__,
            "plans": len(self.times_ms),
            "plan_median_ms": float(np.median(ms)) if ms.size else math.nan,
            "plan_p99_ms": float(np.percentile(ms, 99)) if ms.size else math.nan,
            "plan_failures": len(self.failures),
            "plan_fallbacks": self.fallbacks,
            "plans_widened": sum(r.widened for r in self.records),
        }
        if self.failures:
            out["plan_failure_first"] = self.failures[0]
        return out


def _invalid(plan: object, t: float) -> str:
    """Why ``plan`` cannot be driven at ``t``, or ""."""
    if not isinstance(plan, Plan):
        return f"returned {type(plan).__name__}, not a Plan"
    arrays = (plan.t_s, plan.x_m, plan.y_m, plan.v_mps)
    if any(np.asarray(a).size == 0 or not np.all(np.isfinite(a)) for a in arrays):
        return "returned a plan with non-finite or no states"
    if not plan.covers(t):  # a path without timing covers every time
        return f"returned a plan for t = {plan.t_s[0]:.2f}-{plan.t_s[-1]:.2f} s, not from t = {t:.2f} s"
    return ""
