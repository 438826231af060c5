"""Reference paths: smooth, arc-length parametrised curves in the ground plane.

A :class:`Path` is a parametric cubic B-spline through (or, with ``smoothing_m``, near) the given
points, re-sampled on a uniform arc-length grid of ``ds`` metres. Position, heading and curvature
at any arc length come from that table by linear interpolation (error ~ kappa ds^2 / 8, below a
micrometre at the default 5 cm). Beyond either end the path continues as a straight line along its
end tangent, so an MPC horizon that looks past the end still gets a reference.

Sign conventions: heading psi is counter-clockwise from ground X and continuous (unwrapped, so a
path that turns through more than a full circle has a heading beyond 2 pi); curvature is positive
for left (counter-clockwise) turns; the cross-track error is positive when the car is to the left
of the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.interpolate import splev, splprep

from avctl.errors import ScenarioError


def wrap_angle(a):  # type: ignore[no-untyped-def]
    """Wrap an angle (float or array) to [-pi, pi) [rad]."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


MAX_COORDINATE_M = 2e7
"""Largest coordinate a path point may have [m]: a UTM northing (to 1e7 m, as CommonRoad maps
in UTM give them) passes; a path given in millimetres, or further from its origin than any point
on Earth, does not."""
MAX_LENGTH_M = 200e3
"""Longest path (along its points) [m]; the 5 cm table of a longer one would not fit in memory."""
COARSE_M = 0.5
"""The projection's first search steps this far along the path's table [m]."""


@dataclass(frozen=True)
class Projection:
    """A pose projected onto a path."""

    s_m: float
    """Arc length of the closest point [m]."""
    lateral_error_m: float
    """Signed cross-track distance, positive when the pose is left of the path [m]."""
    heading_error_rad: float
    """Pose heading minus path heading, wrapped to (-pi, pi] [rad]."""


def validate_points(x: np.ndarray, y: np.ndarray, what: str = "path") -> tuple[np.ndarray, np.ndarray]:
    """Check a point list; return it as float arrays or raise :class:`ScenarioError`."""
    try:
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ScenarioError(f"{what}: point coordinates must be numbers") from None
    if x.shape != y.shape:
        raise ScenarioError(f"{what}: {x.size} x values but {y.size} y values")
    bad = ~(np.isfinite(x) & np.isfinite(y))
    if bad.any():
        raise ScenarioError(f"{what}: point {int(np.argmax(bad))} is not finite (NaN or infinite)")
    if x.size < 3:
        raise ScenarioError(f"{what}: needs at least 3 points, got {x.size}")
    if np.max(np.abs(np.concatenate([x, y]))) > MAX_COORDINATE_M:
        raise ScenarioError(f"{what}: coordinates beyond {MAX_COORDINATE_M:g} m (a unit mix-up?)")
    step = np.hypot(np.diff(x), np.diff(y))
    if np.any(step < 1e-9):
        i = int(np.argmax(step < 1e-9))
        raise ScenarioError(f"{what}: points {i} and {i + 1} are the same ({x[i]:g}, {y[i]:g})")
    if np.unique(np.round(np.column_stack([x, y]), 9), axis=0).shape[0] < 3:
        raise ScenarioError(f"{what}: needs at least 3 distinct points")
    length = float(np.sum(step))
    if length > MAX_LENGTH_M:
        raise ScenarioError(f"{what}: {length / 1000:.0f} km long; at most {MAX_LENGTH_M / 1000:g} km")
    return x, y


class Path:
    """A smooth path through points, parametrised by arc length.

    Parameters
    ----------
    x, y
        Points in the ground plane [m], in driving order.
    smoothing_m
        Allowed RMS distance of the curve from the points [m]; 0 interpolates them. Recorded
        traces with piecewise-linear segments need a few centimetres to give a usable curvature.
    ds
        Arc-length spacing of the lookup table [m].
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, smoothing_m: float = 0.0, ds: float = 0.05) -> None:
        x, y = validate_points(x, y)
        if not (smoothing_m >= 0 and math.isfinite(smoothing_m)):
            raise ScenarioError(f"path: smoothing_m must be >= 0, got {smoothing_m}")
        k = min(3, x.size - 1)
        try:
            tck, _ = splprep([x, y], s=x.size * smoothing_m**2, k=k)
        except Exception as exc:  # scipy's fitpack errors are ValueError / TypeError mixes
            raise ScenarioError(f"path: cannot fit a spline through the points ({exc})") from None
        # Arc length s(u) on a dense grid of the spline parameter.
        uu = np.linspace(0.0, 1.0, max(4000, 10 * x.size))
        dx, dy = splev(uu, tck, der=1)
        speed = np.hypot(dx, dy)
        s_of_u = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(uu))])
        self.length_m = float(s_of_u[-1])
        if not self.length_m <= MAX_LENGTH_M:  # before the table is allocated (NaN too)
            raise ScenarioError(
                f"path: the curve through the points is {self.length_m / 1000:.3g} km long, at most "
                f"{MAX_LENGTH_M / 1000:g} km (it swings far from the points: is one out of place?)"
            )
        n = max(3, math.ceil(self.length_m / ds) + 1)
        self.s = np.linspace(0.0, self.length_m, n)
        u = np.interp(self.s, s_of_u, uu)
        px, py = splev(u, tck)
        d1x, d1y = splev(u, tck, der=1)
        d2x, d2y = splev(u, tck, der=2)
        self.x = np.asarray(px)
        self.y = np.asarray(py)
        self.heading = np.unwrap(np.arctan2(d1y, d1x))
        self.curvature = (np.asarray(d1x) * d2y - np.asarray(d1y) * d2x) / np.hypot(d1x, d1y) ** 3
        self.ds = self.s[1] - self.s[0]
        self.points = (x, y)

    @classmethod
    def from_samples(
        cls, s: np.ndarray, x: np.ndarray, y: np.ndarray, heading: np.ndarray, curvature: np.ndarray, ds: float = 0.05
    ) -> Path:
        """A path from samples of a curve already known along its arc length ``s`` (increasing,
        from 0) [m]: positions, continuous heading [rad] and curvature [1/m], re-sampled on the
        uniform table by linear interpolation (a planner's trajectory, whose geometry it computed:
        no spline fit, a few microseconds)."""
        s = np.asarray(s, dtype=float)
        if s.size < 2 or not np.all(np.diff(s) > 0):
            raise ScenarioError(f"path: {s.size} samples, arc length not increasing")
        path = cls.__new__(cls)
        path.length_m = float(s[-1] - s[0])
        n = max(3, math.ceil(path.length_m / ds) + 1)
        path.s = np.linspace(0.0, path.length_m, n)
        q = s[0] + path.s
        path.x, path.y = np.interp(q, s, x), np.interp(q, s, y)
        path.heading, path.curvature = np.interp(q, s, heading), np.interp(q, s, curvature)
        path.ds = path.s[1] - path.s[0]
        path.points = (np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return path

    # ---- queries -----------------------------------------------------------------------------

    def position(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Ground position at arc length ``s`` [m], extrapolated straight beyond the ends."""
        s = np.asarray(s, dtype=float)
        sc = np.clip(s, 0.0, self.length_m)
        x = np.interp(sc, self.s, self.x)
        y = np.interp(sc, self.s, self.y)
        over = s - sc
        h = np.interp(sc, self.s, self.heading)
        return x + over * np.cos(h), y + over * np.sin(h)

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Tangent heading [rad] (continuous) at arc length ``s``."""
        return np.interp(np.clip(s, 0.0, self.length_m), self.s, self.heading)

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature [1/m] at arc length ``s``; zero beyond the ends."""
        return np.interp(s, self.s, self.curvature, left=0.0, right=0.0)  # the grid spans [0, length] exactly

    def tighter_than(self, radius_m: float, min_length_m: float = 0.5) -> list[tuple[float, float, float]]:
        """Stretches where the path turns tighter than ``radius_m`` (no car with that turning radius
        can follow them): ``(s_start, s_end, smallest radius)`` [m], each at least ``min_length_m``."""
        tight = np.abs(self.curvature) > 1.0 / radius_m
        edges = np.flatnonzero(np.diff(np.concatenate([[0], tight.astype(np.int8), [0]])))
        out = []
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if self.s[b - 1] - self.s[a] >= min_length_m:
                k = float(np.max(np.abs(self.curvature[a:b])))
                out.append((float(self.s[a]), float(self.s[b - 1]), 1.0 / k))
        return out

    def window(self, s_guess: float, back_m: float, ahead_m: float) -> tuple[int, int]:
        """The table points [lo, hi) a projection near ``s_guess`` searches: ``back_m`` behind it
        to ``ahead_m`` ahead (two at least)."""
        lo = max(0, int((s_guess - back_m) / self.ds))
        hi = min(self.s.size, int((s_guess + ahead_m) / self.ds) + 2)
        if hi - lo < 2:
            lo, hi = max(0, self.s.size - 2), self.s.size
        return lo, hi

    def project(
        self,
        x: float,
        y: float,
        psi: float | None = None,
        s_guess: float | None = None,
        back_m: float = 10.0,
        ahead_m: float = 30.0,
    ) -> Projection:
        """Closest point of the path to ``(x, y)``.

        With ``s_guess`` the search is limited to ``[s_guess - back_m, s_guess + ahead_m]``, which
        keeps it on the right branch of paths that come back near themselves; without it the whole
        path is searched.
        """
        lo, hi = (0, self.s.size) if s_guess is None else self.window(s_guess, back_m, ahead_m)
        s, lateral, h = project_point(self.s, self.x, self.y, self.heading, lo, hi, float(x), float(y))
        heading_error = 0.0 if psi is None else float(wrap_angle(psi - h))
        return Projection(s, lateral, heading_error)


def project_many(path: Path, xs: np.ndarray, ys: np.ndarray, s_guess: float, back_m: float, ahead_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """:meth:`Path.project` of many points at once, each searched within ``[s_guess - back_m,
    s_guess + ahead_m]``: (stations, signed offsets, path headings) [m, m, rad]."""
    lo, hi = path.window(s_guess, back_m, ahead_m)
    return _project_many(path.s, path.x, path.y, path.heading, lo, hi, np.asarray(xs, float), np.asarray(ys, float))


@njit(cache=True)
def _project_many(table_s, xs, ys, hs, lo, hi, px, py):  # type: ignore[no-untyped-def]
    n = px.shape[0]
    s, d, h = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        s[i], d[i], h[i] = project_point(table_s, xs, ys, hs, lo, hi, px[i], py[i])
    return s, d, h


def easing_stations(path: Path, step_m: float = 0.5) -> np.ndarray:
    """The stations :func:`eased_offsets` works on: ``step_m`` apart along ``path`` [m]."""
    return np.arange(0.0, path.length_m + 0.5 * step_m, step_m)


def eased_offsets(
    path: Path, s: np.ndarray, room_left: np.ndarray, room_right: np.ndarray, weight: float = 1e-3
) -> np.ndarray:
    """Offsets ``d(s)`` from ``path`` (positive to the left) [m] that ease its sharp curvature
    changes: the least ``sum (dk/ds)^2 + weight d^2`` of the offset line's curvature
    ``k + k^2 d + d''`` (to first order in ``d``), on the even stations ``s``
    (:func:`easing_stations`), with ``d`` within ``room_left`` and ``-room_right`` there (<= 0:
    none, the line held on the path). A car whose steering is slow takes a turn's entry and exit
    along such a line, within its lane, instead of the lane's centre line with its curvature
    stepping at every lanelet joint. ``weight`` [1/m^6] sets how sharp a change must be to be
    worth an offset: the curvature of a road's gentle bends is left as it is. Solved as sparse
    least squares, the room enforced by re-weighting the offsets that exceed it."""
    from scipy.sparse import diags, eye
    from scipy.sparse.linalg import spsolve

    n = s.size
    if n < 5:
        return np.zeros(n)
    step = float(s[1] - s[0])
    k = np.asarray(path.curvature_at(s))
    d2 = diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n)) / step**2  # d'' at stations 1..n-2
    inner = diags(k[1:-1] ** 2, 1, shape=(n - 2, n)) + d2  # the offset's share of the curvature
    d1 = diags([-1.0, 1.0], [0, 1], shape=(n - 3, n - 2)) / step
    m = (d1 @ inner).tocsr()
    c = d1 @ k[1:-1]
    lo, hi = -np.maximum(room_right, 0.0), np.maximum(room_left, 0.0)
    w = np.where((hi - lo) < 1e-3, 1e9, 1.0)  # no room: held on the path
    mtm, rhs = (m.T @ m).tocsc(), -(m.T @ c)
    d = np.zeros(n)
    for _ in range(12):
        d = spsolve(mtm + weight * diags(w) + 1e-12 * eye(n), rhs)
        over = (d > hi + 1e-3) | (d < lo - 1e-3)
        if not over.any():
            break
        w = np.where(over, w * 10.0, w)
    return np.asarray(d)  # (not clipped: a clip's kink is a curvature spike; the room is kept within a mm)


def offset_path(path: Path, s: np.ndarray, d: np.ndarray) -> Path:
    """The path ``d(s)`` to the left of ``path`` (``s`` stations along it) [m]."""
    x, y = path.position(s)
    h = path.heading_at(s)
    return Path(x - d * np.sin(h), y + d * np.cos(h))


def from_curvature(segments: list[tuple[float, float, float]], step_m: float = 0.25) -> Path:
    """A path from the origin heading +X through segments ``(length [m], curvature at start, at
    end [1/m])``, curvature linear along each (clothoids, arcs, straights)."""
    kappa, length = [], 0.0
    for seg_len, k0, k1 in segments:
        n = max(2, round(seg_len / step_m))
        kappa.append(np.linspace(k0, k1, n, endpoint=False))
        length += seg_len
    k = np.concatenate(kappa)
    ds = length / k.size
    heading = np.concatenate([[0.0], np.cumsum(k) * ds])
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1] + 0.5 * k * ds)) * ds])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1] + 0.5 * k * ds)) * ds])
    return Path(x, y)


@njit(cache=True)
def interp_uniform(s, table_s, values):  # type: ignore[no-untyped-def]
    """Linear interpolation on the uniform table, clamped at the ends."""
    n = table_s.shape[0]
    ds = table_s[1] - table_s[0]
    q = min(max(s, 0.0), table_s[n - 1])
    i = min(int(q / ds), n - 2)
    w = (q - table_s[i]) / ds
    return values[i] * (1.0 - w) + values[i + 1] * w


@njit(cache=True)
def project_point(table_s, xs, ys, hs, lo, hi, x, y):  # type: ignore[no-untyped-def]
    """Nearest table point in [lo, hi), refined along its tangent; (s, signed lateral, heading).

    The nearest point is searched every ``COARSE_M`` first, then point by point around the
    nearest of those (a path's distance from a point has one minimum within a metre: the paths are
    smoothed to a car's turning radius, 4 m and more).

    Beyond either end the path continues straight along its end tangent (as :meth:`Path.position`).
    """
    stride = max(1, int(COARSE_M / (table_s[1] - table_s[0])))
    best, i = np.inf, lo
    for j in range(lo, hi, stride):
        d2 = (xs[j] - x) ** 2 + (ys[j] - y) ** 2
        if d2 < best:
            best, i = d2, j
    for j in range(max(lo, i - stride), min(hi, i + stride + 1)):
        d2 = (xs[j] - x) ** 2 + (ys[j] - y) ** 2
        if d2 < best:
            best, i = d2, j
    tx, ty = math.cos(hs[i]), math.sin(hs[i])
    s = table_s[i] + (x - xs[i]) * tx + (y - ys[i]) * ty
    n = table_s.shape[0]
    if 0 < i < n - 1:
        s = min(max(s, table_s[i - 1]), table_s[i + 1])
    sc = min(max(s, 0.0), table_s[n - 1])
    h = interp_uniform(sc, table_s, hs)
    px = interp_uniform(sc, table_s, xs) + (s - sc) * math.cos(h)
    py = interp_uniform(sc, table_s, ys) + (s - sc) * math.sin(h)
    lateral = -(x - px) * math.sin(h) + (y - py) * math.cos(h)
    return s, lateral, h
