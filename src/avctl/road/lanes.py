"""The lanes beside a reference path, in its Frenet frame: what a planner may use of the road.

A :class:`LaneMap` gives, along the path's arc length ``s``, the drivable corridor (the lane the
path runs in and its neighbours that run the same way) and each lane's centre line, as signed
offsets from the path (positive to the left) [m]. Row ``own`` of ``centres_m`` is the path's own
lane; the rows above it are its left neighbours, those below its right ones (NaN where a lane is
not there); a neighbour may run the other way (``oncoming``: a two-way road's other lane, to pass
over). CommonRoad files build it from their lanelets
(:func:`avctl.road.commonroad.load_commonroad`); a scenario without a map has one lane of
:data:`DEFAULT_LANE_WIDTH_M` around its path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_LANE_WIDTH_M = 3.5
"""The width of the lane assumed around a path without a map [m]."""


@dataclass(frozen=True, eq=False)
class LaneMap:
    """The drivable corridor and the lane centres along a path (see the module doc)."""

    s_m: np.ndarray
    """Stations along the path, evenly spaced from 0 [m]."""
    left_m: np.ndarray
    """The corridor's left edge at each station [m] (> 0)."""
    right_m: np.ndarray
    """The corridor's right edge at each station [m] (< 0)."""
    centres_m: np.ndarray
    """Lane centres (lanes x stations) [m]; NaN where the lane is not there."""
    own: int
    """The row of the path's own lane in ``centres_m``."""
    own_left_m: np.ndarray | None = None
    """The own lane's left boundary at each station [m] (NaN off the lanes; None: the corridor's)."""
    own_right_m: np.ndarray | None = None
    """The own lane's right boundary at each station [m] (NaN off the lanes; None: the corridor's)."""
    oncoming: np.ndarray | None = None
    """Where a lane runs the other way (lanes x stations; None: nowhere): an oncoming lane, which
    the corridor takes in where the line to it may be crossed."""

    def oncoming_rows(self, s: float) -> set[int]:
        """The rows (relative to the own lane) of the lanes at ``s`` that run the other way."""
        if self.oncoming is None:
            return set()
        return {int(r) - self.own for r in np.flatnonzero(self.oncoming[:, self.index(s)])}

    @staticmethod
    def single(length_m: float, width_m: float = DEFAULT_LANE_WIDTH_M, step_m: float = 1.0) -> LaneMap:
        """One lane of ``width_m`` centred on a path of ``length_m``."""
        s = np.arange(0.0, max(length_m, step_m) + step_m, step_m)
        half = np.full_like(s, 0.5 * width_m)
        return LaneMap(s, half, -half, np.zeros((1, s.size)), 0)

    def index(self, s: float) -> int:
        """The station's index (the nearest grid point at or before ``s``, clamped)."""
        step = self.s_m[1] - self.s_m[0] if self.s_m.size > 1 else 1.0
        return int(min(max(math.floor(s / step), 0), self.s_m.size - 1))

    def corridor(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(left edge, right edge) at stations ``s`` [m] (held beyond the ends)."""
        return np.interp(s, self.s_m, self.left_m), np.interp(s, self.s_m, self.right_m)

    def lanes_at(self, s: float) -> list[tuple[int, float]]:
        """The lanes present at ``s``: (row relative to the own lane, centre offset [m])."""
        i = self.index(s)
        return [(row - self.own, float(c)) for row, c in enumerate(self.centres_m[:, i]) if math.isfinite(c)]

    def lane_of(self, s: float, d: float) -> int:
        """The row (relative to the own lane) of the lane whose centre is nearest the offset ``d``
        at ``s``."""
        lanes = self.lanes_at(s)
        return min(lanes, key=lambda rc: abs(rc[1] - d))[0] if lanes else 0
