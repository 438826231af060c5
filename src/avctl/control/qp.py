"""The dense QP interface the MPC calls: ``min 1/2 z'Hz + f'z  s.t.  bl <= [z; A z] <= bu``.

DAQP (a dual active-set solver for small dense QPs: exact, no tolerance tuning) does the work.
The first ``len(bu) - A.shape[0]`` entries of the bounds are simple bounds on the first variables.
"""

from __future__ import annotations

import math
import time
from enum import IntEnum
from typing import NamedTuple

import daqp
import numpy as np


class QPStatus(IntEnum):
    """Solver outcome (DAQP's exit flags, grouped)."""

    OPTIMAL = 1
    SOFT_OPTIMAL = 2
    INFEASIBLE = -1
    CYCLING = -2
    UNBOUNDED = -3
    ITERATION_LIMIT = -4
    NONCONVEX = -5
    OTHER = -99

    @property
    def ok(self) -> bool:
        return self.value > 0


class QPResult(NamedTuple):
    """A solve's outcome (a named tuple: built once a step, it costs less than a dataclass)."""

    x: np.ndarray
    status: QPStatus
    iterations: int
    solve_time_s: float


_STATUS = {status.value: status for status in QPStatus}


def solve_qp(
    h: np.ndarray, f: np.ndarray, a: np.ndarray, bu: np.ndarray, bl: np.ndarray, sense: np.ndarray
) -> QPResult:
    """Solve one QP with DAQP; never raises on a solver failure (the status says it)."""
    t0 = time.perf_counter()
    try:
        x, _, flag, info = daqp.solve(h, f, a, bu, bl, sense)
    except Exception:  # a malformed problem from upstream is still not a crash of the run
        return QPResult(np.zeros(h.shape[0]), QPStatus.OTHER, 0, time.perf_counter() - t0)
    status = _STATUS.get(flag, QPStatus.OTHER)
    # x'x is finite exactly when every entry is (short of 1e154, no step's answer).
    if status.value > 0 and not math.isfinite(x @ x):
        status = QPStatus.OTHER
    return QPResult(x, status, int(info["iterations"]), time.perf_counter() - t0)
