"""Path geometry and projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.errors import ScenarioError
from avctl.road.library import load_scenario
from avctl.road.path import Path


def circle_points(r: float, turns: float = 1.0, n: int = 200):
    a = np.linspace(0.0, turns * 2 * math.pi, n)
    return r * np.sin(a), r - r * np.cos(a)  # starts at the origin heading +X, centre (0, r)


@pytest.mark.parametrize("r", [10.0, 50.0, 400.0])
def test_curvature_of_sampled_circle(r):
    path = Path(*circle_points(r, 0.75))
    inner = (path.s > 0.1 * path.length_m) & (path.s < 0.9 * path.length_m)
    np.testing.assert_allclose(path.curvature[inner], 1.0 / r, rtol=0.005)
    assert path.length_m == pytest.approx(0.75 * 2 * math.pi * r, rel=1e-4)


def test_projection_on_a_straight_line():
    path = Path(np.array([0.0, 10.0, 20.0, 30.0]), np.zeros(4))
    p = path.project(12.5, 0.7, psi=0.1)
    assert p.s_m == pytest.approx(12.5, abs=1e-6)
    assert p.lateral_error_m == pytest.approx(0.7, abs=1e-9)
    assert p.heading_error_rad == pytest.approx(0.1)
    assert path.project(5.0, -1.2).lateral_error_m == pytest.approx(-1.2)


def test_projection_on_a_circle_beyond_a_full_turn():
    r = 30.0
    path = Path(*circle_points(r, 1.5, 400))
    assert path.heading[-1] - path.heading[0] == pytest.approx(3 * math.pi, rel=1e-4)
    # A point 0.5 m outside the circle at 1.25 turns: the same place as 0.25 turns, told apart by s_guess.
    s_true = 1.25 * 2 * math.pi * r
    a = 1.25 * 2 * math.pi
    x, y = (r + 0.5) * math.sin(a), r - (r + 0.5) * math.cos(a)
    p = path.project(x, y, psi=a + 0.02, s_guess=s_true - 2.0)
    assert p.s_m == pytest.approx(s_true, abs=0.01)
    assert p.lateral_error_m == pytest.approx(-0.5, abs=1e-3)  # outside a left turn is to the right
    assert p.heading_error_rad == pytest.approx(0.02, abs=1e-3)
    early = path.project(x, y, s_guess=0.25 * 2 * math.pi * r)
    assert early.s_m == pytest.approx(0.25 * 2 * math.pi * r, abs=0.01)


def test_the_coarse_then_fine_search_finds_the_nearest_table_point():
    # An S of 4.2 m radius turns (a car's tightest) and points up to 3 m off it: the projection's
    # two-stage search lands on the table point a search of every point finds.
    from avctl.road.path import from_curvature, project_many

    path = from_curvature([(10.0, 0.0, 0.0), (6.0, 1 / 4.2, 1 / 4.2), (6.0, -1 / 4.2, -1 / 4.2), (10.0, 0.0, 0.0)])
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, path.length_m, 400)
    x, y = path.position(s)
    h = path.heading_at(s)
    off = rng.uniform(-3.0, 3.0, s.size)
    px, py = x - off * np.sin(h), y + off * np.cos(h)
    got, _, _ = project_many(path, px, py, 0.0, 1.0, path.length_m + 1.0)
    for k in range(s.size):
        i = int(np.argmin((path.x - px[k]) ** 2 + (path.y - py[k]) ** 2))
        along = (px[k] - path.x[i]) * math.cos(path.heading[i]) + (py[k] - path.y[i]) * math.sin(path.heading[i])
        ref = path.s[i] + along
        if 0 < i < path.s.size - 1:
            ref = min(max(ref, path.s[i - 1]), path.s[i + 1])
        assert got[k] == pytest.approx(ref, abs=1e-9), (k, s[k], off[k])


def test_projection_on_the_general_trajectory_recovers_arc_length():
    path = load_scenario("paper-general").path
    rng = np.random.default_rng(3)
    s_guess = 0.0
    for s in np.linspace(0.0, path.length_m - 1.0, 300):
        offset = rng.uniform(-1.0, 1.0)
        x, y = path.position(s)
        h = float(path.heading_at(s))
        px, py = float(x) - offset * math.sin(h), float(y) + offset * math.cos(h)
        p = path.project(px, py, psi=h, s_guess=s_guess)
        assert p.s_m == pytest.approx(s, abs=0.02)
        assert p.lateral_error_m == pytest.approx(offset, abs=0.01)
        s_guess = p.s_m


def test_extrapolates_straight_beyond_the_ends():
    path = Path(np.array([0.0, 10.0, 20.0]), np.array([0.0, 0.0, 0.0]))
    x, y = path.position(25.0)
    assert (float(x), float(y)) == pytest.approx((25.0, 0.0))
    assert float(path.curvature_at(25.0)) == 0.0


@pytest.mark.parametrize(
    ("x", "y", "message"),
    [
        ([0.0, 1.0], [0.0, 0.0], "at least 3 points"),
        ([0.0, 1.0, float("nan")], [0.0, 0.0, 0.0], "point 2 is not finite"),
        ([0.0, 1.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0], "points 1 and 2 are the same"),
        ([0.0, 1.0, 2.0], [0.0, 0.0], "3 x values but 2 y values"),
        ([0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], "at least 3 distinct points"),
        # 90 km of points, but the spline through them swings out 5,900 km: its 5 cm table took
        # 24 GB (the fuzzed loaders found it; the machine killed the process).
        ([0.0, 20.0, 40.0, 60.0], [0.0, 0.0, 2.0, 9e4], "the curve through the points is 5.93e"),
    ],
)
def test_bad_points_are_scenario_errors(x, y, message):
    with pytest.raises(ScenarioError, match=message):
        Path(np.array(x), np.array(y))


def _turn(radius: float = 8.0) -> Path:
    """40 m straight, a quarter circle of ``radius`` to the left, 40 m straight: the curvature
    steps at both ends of the arc, as a junction's lanelet centre line does."""
    from avctl.road.path import from_curvature

    k = 1.0 / radius
    return from_curvature([(40.0, 0.0, 0.0), (0.5 * math.pi * radius, k, k), (40.0, 0.0, 0.0)], step_m=0.1)


def _curvature_rate(path: Path) -> np.ndarray:
    return np.abs(np.gradient(path.curvature, path.s))


def test_easing_spreads_a_curvature_step_within_the_room():
    from avctl.road.path import eased_offsets, easing_stations, offset_path

    path = _turn()
    s = easing_stations(path)
    room = np.full(s.size, 0.4)
    d = eased_offsets(path, s, room, room)
    eased = offset_path(path, s, d)
    # Where the curvature steps the eased line's rate is a fraction of the centre line's, its
    # curvature barely above the arc's (a long arc: it is not cut); 40 m away, back on the path.
    assert _curvature_rate(eased).max() < 0.35 * _curvature_rate(path).max()
    assert np.abs(eased.curvature).max() < 1.05 / 8.0
    assert np.all(np.abs(d) <= 0.4 + 2e-3) and np.abs(d).max() > 0.2
    assert abs(d[0]) < 5e-3 and abs(d[-1]) < 5e-3
    # No room on the right: none used (and less eased).
    d_left = eased_offsets(path, s, room, np.zeros_like(room))
    assert d_left.min() > -2e-3
    assert _curvature_rate(offset_path(path, s, d_left)).max() < _curvature_rate(path).max()


def test_easing_leaves_a_straight_and_a_gentle_bend_alone():
    from avctl.road.path import eased_offsets, easing_stations, from_curvature

    gentle = from_curvature([(50.0, 0.0, 0.0), (150.0, 0.0, 1 / 300)])
    for path in (Path(np.linspace(0, 100, 11), np.zeros(11)), gentle):
        s = easing_stations(path)
        d = eased_offsets(path, s, np.full(s.size, 0.4), np.full(s.size, 0.4))
        assert np.abs(d).max() < 0.02
