"""Where a car may be: the road's area as a raster (:class:`RoadArea`), and a compiled test of a
rectangular footprint against it (:func:`outside_points`).

CommonRoad's checker judges a solution's car against the road's boundary: triangles that cover
the area outside the union of the lanelets (its drivability checker's ``triangulation``). A planner
that keeps to its route's lanes in the route's Frenet frame misses where that boundary is not what
the lanes say: the gore between two lanelets that diverge, the corner a junction's route cuts, a
lanelet that narrows, a sliver where two lanelets do not quite meet. The raster is that boundary
itself, where it can be built (:meth:`RoadArea.of_boundary`: a cell is off the road where a
boundary triangle covers its centre or one of its edges crosses it, so that a sliver narrower than
a cell is off too); else the lanelets' union (:meth:`RoadArea.of_polygons`: closed by a cell, the
hairline where two lanelets meet is road, then eroded by one, so that a sliver between two is not).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

CELL_M = 0.1
"""The raster's cell [m]: the depth by which it may differ from the boundary."""
MAX_CELLS = 20_000_000
"""A raster of more cells than this (20 MB; a motorway's 2 km) takes cells twice as large."""
UNION_EDGE_POINTS = 2
"""The lanelets' union's raster lies a cell inside it: a footprint on the road may have this many
of its outline's points off it."""
OUTLINE_STEP_M = 0.2
"""A footprint's outline is tested every this far, its corners included [m]."""


@dataclass(frozen=True, eq=False)
class RoadArea:
    """The road's area on a grid: ``inside[row, col]`` for the cell centred at
    ``(x0 + col cell_m, y0 + row cell_m)``; outside the grid is off the road."""

    x0: float
    y0: float
    cell_m: float
    inside: np.ndarray
    edge_points: int = 0
    """How many of a footprint's outline points may fall off the raster while the footprint is
    on the road (the raster's edge a cell inside the lanelets': the lanelets' union's)."""

    @staticmethod
    def of_polygons(polygons: Sequence[np.ndarray], box: tuple[float, float, float, float],
                    cell_m: float = 2 * CELL_M) -> RoadArea:  # fmt: skip
        """The union of ``polygons`` (each an (n, 2) array of vertices) within ``box`` = (x min,
        x max, y min, y max), each cell road where its centre and its four neighbours' are."""
        x_min, x_max, y_min, y_max = box
        nx, ny = int(math.ceil((x_max - x_min) / cell_m)) + 1, int(math.ceil((y_max - y_min) / cell_m)) + 1
        covered = np.zeros((ny, nx), dtype=np.bool_)
        for vertices in polygons:
            _fill(covered, np.asarray(vertices, dtype=float), float(x_min), float(y_min), float(cell_m))
        # Closed (a hairline between two lanelets that meet, which the cells' centres straddle, is
        # road), then eroded by a cell: a sliver between lanelets, which the checker keeps, is not.
        closed = _eroded(_dilated(covered))
        return RoadArea(float(x_min), float(y_min), float(cell_m), _eroded(closed), UNION_EDGE_POINTS)

    @staticmethod
    def of_boundary(triangles: Sequence[np.ndarray], box: tuple[float, float, float, float],
                    cell_m: float = CELL_M) -> RoadArea:  # fmt: skip
        """The road within ``box`` = (x min, x max, y min, y max) as the checker's road boundary
        leaves it: off where one of its ``triangles`` (each 3 x 2 vertices) covers a cell's centre
        or an edge of one crosses the cell."""
        x_min, x_max, y_min, y_max = box
        while (x_max - x_min) * (y_max - y_min) / cell_m**2 > MAX_CELLS:  # a long road: coarser
            cell_m *= 2.0
        nx, ny = int(math.ceil((x_max - x_min) / cell_m)) + 1, int(math.ceil((y_max - y_min) / cell_m)) + 1
        off = np.zeros((ny, nx), dtype=np.bool_)
        for vertices in triangles:
            v = np.asarray(vertices, dtype=float)
            _fill(off, v, float(x_min), float(y_min), float(cell_m))
            _trace_edges(off, v, float(x_min), float(y_min), float(cell_m))
        return RoadArea(float(x_min), float(y_min), float(cell_m), ~off)

    def with_road(self, polygons: Sequence[np.ndarray]) -> RoadArea:
        """This area with ``polygons`` (each an (n, 2) array of vertices) road too."""
        inside = self.inside.copy()
        for vertices in polygons:
            _fill(inside, np.asarray(vertices, dtype=float), self.x0, self.y0, self.cell_m)
        return RoadArea(self.x0, self.y0, self.cell_m, inside, self.edge_points)

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (``x``, ``y``) [m] is on the road."""
        return bool(_on(self.inside, self.x0, self.y0, self.cell_m, x, y))


def _dilated(cells: np.ndarray) -> np.ndarray:
    """``cells`` grown by one cell (a plus)."""
    out = cells.copy()
    out[1:, :] |= cells[:-1, :]
    out[:-1, :] |= cells[1:, :]
    out[:, 1:] |= cells[:, :-1]
    out[:, :-1] |= cells[:, 1:]
    return out


def _eroded(cells: np.ndarray) -> np.ndarray:
    """``cells`` shrunk by one cell (a plus)."""
    out = cells.copy()
    out[1:, :] &= cells[:-1, :]
    out[:-1, :] &= cells[1:, :]
    out[:, 1:] &= cells[:, :-1]
    out[:, :-1] &= cells[:, 1:]
    return out


@njit(cache=True)
def _fill(covered, v, x0, y0, cell):  # type: ignore[no-untyped-def]
    """Mark the cells whose centre lies inside polygon ``v`` (n x 2 vertices, even-odd), row by
    row: where the row's line crosses the polygon's edges, between each pair of crossings."""
    n = v.shape[0]
    r0 = max(int(math.floor((v[:, 1].min() - y0) / cell)), 0)
    r1 = min(int(math.ceil((v[:, 1].max() - y0) / cell)), covered.shape[0] - 1)
    xs = np.empty(n)
    for row in range(r0, r1 + 1):
        y = y0 + row * cell
        m = 0
        for k in range(n):
            ax, ay = v[k, 0], v[k, 1]
            bx, by = v[(k + 1) % n, 0], v[(k + 1) % n, 1]
            if (ay <= y < by) or (by <= y < ay):
                xs[m] = ax + (y - ay) * (bx - ax) / (by - ay)
                m += 1
        crossings = np.sort(xs[:m])
        for k in range(0, m - 1, 2):
            c0 = max(int(math.ceil((crossings[k] - x0) / cell)), 0)
            c1 = min(int(math.floor((crossings[k + 1] - x0) / cell)), covered.shape[1] - 1)
            for col in range(c0, c1 + 1):
                covered[row, col] = True


@njit(cache=True)
def _trace_edges(cells, v, x0, y0, cell):  # type: ignore[no-untyped-def]
    """Mark every cell that polygon ``v``'s edges cross (walked a quarter cell at a time)."""
    n = v.shape[0]
    for k in range(n):
        ax, ay = v[k, 0], v[k, 1]
        bx, by = v[(k + 1) % n, 0], v[(k + 1) % n, 1]
        steps = int(math.ceil(math.hypot(bx - ax, by - ay) / (0.25 * cell))) + 1
        for i in range(steps + 1):
            w = i / steps
            col = int(math.floor((ax + w * (bx - ax) - x0) / cell + 0.5))
            row = int(math.floor((ay + w * (by - ay) - y0) / cell + 0.5))
            if 0 <= row < cells.shape[0] and 0 <= col < cells.shape[1]:
                cells[row, col] = True


@njit(cache=True)
def _on(inside, x0, y0, cell, x, y):  # type: ignore[no-untyped-def]
    """Whether the point (x, y) falls in a road cell (the nearest cell's centre)."""
    col = int(math.floor((x - x0) / cell + 0.5))
    row = int(math.floor((y - y0) / cell + 0.5))
    if row < 0 or col < 0 or row >= inside.shape[0] or col >= inside.shape[1]:
        return False
    return inside[row, col]


@njit(cache=True)
def outside_points(inside, x0, y0, cell, x, y, psi, front, rear, half):  # type: ignore[no-untyped-def]
    """How many points of the outline of a footprint reaching ``front`` ahead of (``x``, ``y``)
    along ``psi``, ``rear`` behind and ``half`` to either side [m] fall off the road (the outline
    sampled every ``OUTLINE_STEP_M`` or closer, its corners included)."""
    c, s = math.cos(psi), math.sin(psi)
    n_long = max(2, int(math.ceil((front + rear) / OUTLINE_STEP_M)) + 1)
    n_wide = max(2, int(math.ceil(2.0 * half / OUTLINE_STEP_M)) + 1)
    count = 0
    for i in range(n_long):  # the two long sides
        ell = -rear + (front + rear) * i / (n_long - 1)
        for w in (half, -half):
            if not _on(inside, x0, y0, cell, x + ell * c - w * s, y + ell * s + w * c):
                count += 1
    for i in range(1, n_wide - 1):  # the two ends, between the corners
        w = -half + 2.0 * half * i / (n_wide - 1)
        for ell in (front, -rear):
            if not _on(inside, x0, y0, cell, x + ell * c - w * s, y + ell * s + w * c):
                count += 1
    return count


__all__ = ["CELL_M", "OUTLINE_STEP_M", "RoadArea", "outside_points"]
