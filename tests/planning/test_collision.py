"""The planner's compiled collision test against commonroad-drivability-checker's ``RectOBB``, and
the headway it keeps both ways."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.planning.collision import first_collision, footprint_overlaps


def test_rectangles_overlap_as_the_drivability_checker_says():
    pycrcc = pytest.importorskip("commonroad_dc.pycrcc")
    rng = np.random.default_rng(7)
    agree = touching = 0
    for _ in range(4000):
        a = rng.uniform([-6, -6, -np.pi, 1, 0.5], [6, 6, np.pi, 6, 2.5])
        b = rng.uniform([-6, -6, -np.pi, 1, 0.5], [6, 6, np.pi, 6, 2.5])

        def obb(r, grow=0.0):
            return pycrcc.RectOBB(0.5 * r[3] + grow, 0.5 * r[4] + grow, r[2], r[0], r[1])

        theirs = obb(a).collide(obb(b))
        if obb(a, -1e-6).collide(obb(b)) != obb(a, 1e-6).collide(obb(b)):
            touching += 1  # within a micrometre of touching: either answer is right
            continue
        ours = footprint_overlaps(a[0], a[1], a[2], a[3], a[4], b[0], b[1], b[2], b[3], b[4])
        assert ours == theirs, (a, b)
        agree += 1
    assert agree > 3900 and 0 < sum(footprint_overlaps(0, 0, 0, 4, 2, x, 0, 0, 4, 2) for x in (3.9, 4.1)) < 2


def _straight(v, n=31, dt=0.1, x0=0.0):
    t = dt * np.arange(n)
    return x0 + v * t, np.zeros(n), np.zeros(n), np.full(n, v)


def _user(x, v):
    n = x.size
    return x[None, :], np.zeros((1, n)), np.zeros((1, n)), np.full((1, n), v)


def test_the_first_step_of_contact_and_the_headway_both_ways():
    x, y, psi, v = _straight(10.0)  # ours: 10 m/s, 2.5 m ahead and 2.0 m behind its reference point
    size = (np.array([4.0]), np.array([1.8]))
    # A car standing 20 m ahead: our front (x + 2.5) meets its rear (18) when x = 15.5, at 1.55 s.
    ox, oy, op, ov = _user(np.full(31, 20.0), 0.0)
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.0, 1.0, ox, oy, op, ov, *size) == 16
    # With 0.3 s of headway (3 m at 10 m/s) from the start: at x = 12.5, step 13.
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.3, 1.0, ox, oy, op, ov, *size) == 13
    # A car 12 m behind at 20 m/s: its front (x_o + 2) meets our rear (x - 2) when 10 t = 8, step 8;
    # with the headway it keeps ahead of itself (6 m at 20 m/s) when 10 t = 2, step 2.
    ox, oy, op, ov = _user(-12.0 + 20.0 * 0.1 * np.arange(31), 20.0)
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.0, 1.0, ox, oy, op, ov, *size) == 8
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.3, 1.0, ox, oy, op, ov, *size) == 2
    # One lane over (3.5 m): never; absent (NaN): never; the present (step 0) is not judged.
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.3, 1.0, ox, oy + 3.5, op, ov, *size) == -1
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.3, 1.0, ox * np.nan, oy, op, ov, *size) == -1
    inside = _user(np.full(31, 0.0), 0.0)
    assert first_collision(x, y, psi, v, 2.5, 2.0, 0.9, 0.0, 1.0, *inside, *size) == 1
