"""The sampling planner's geometry kernels: the footprint against the corridor's edges, and the
curvature's rate over a window."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avctl.planning.frenet import joint_feasible
from avctl.planning.profiles import corridor_excess

DS = 0.5
LEFT, RIGHT = np.full(41, 1.75), np.full(41, -1.75)  # a 3.5 m lane on a 0.5 m grid
FRONT, REAR, HALF = 2.3, 2.3, 0.9


def _excess(d, dth, kappa=0.0, k=20, left=LEFT, right=RIGHT):
    return corridor_excess(d, dth, kappa, k, FRONT, REAR, HALF, left, right, DS)


def test_a_car_along_its_lane_reaches_its_sides():
    assert _excess(0.0, 0.0) == pytest.approx(0.9 - 1.75)
    assert _excess(0.5, 0.0) == pytest.approx(0.5 + 0.9 - 1.75)


def test_a_turned_car_reaches_out_with_its_corners():
    # 0.3 rad from the lane, 0.4 m left of its centre: the sides at the reference point are inside
    # (0.4 + 0.9 cos 0.3 < 1.75), the front-left corner 2.3 sin 0.3 further out is not.
    dth = 0.3
    assert 0.4 + HALF * math.cos(dth) < 1.75
    corner = 0.4 + FRONT * math.sin(dth) + HALF * math.cos(dth)
    assert _excess(0.4, dth) == pytest.approx(corner - 1.75)
    assert _excess(-0.4, -dth) == pytest.approx(corner - 1.75)  # mirrored: the front-right corner


def test_on_a_tight_curve_a_straight_body_swings_out():
    # Along a 6 m radius bend to the left, centred in the lane: the front and rear outer corners
    # stand l^2 / 2R outside the body's line.
    swing = 0.5 * FRONT**2 / 6.0
    assert _excess(0.0, 0.0, kappa=1 / 6.0) == pytest.approx(HALF + swing - 1.75, abs=1e-9)


def test_each_corner_is_judged_where_it_is_along_the_road():
    # The lane narrows 2 m ahead of the car (a parked car's edge): the front corners are judged
    # there, the sides at the car.
    narrow = LEFT.copy()
    narrow[24:] = 1.0  # from 2 m ahead of station 20
    assert _excess(0.0, 0.0, left=narrow) == pytest.approx(0.9 - 1.0)
    assert _excess(0.0, 0.0, k=10, left=narrow) == pytest.approx(0.9 - 1.75)  # 7.7 m before it


def _one_candidate(kappa_row: np.ndarray, speed: float, window: int, rate: float) -> bool:
    """One lateral candidate of curvature ``kappa_row`` (every 0.5 m) driven at ``speed``."""
    n_t = 41
    s_rel = speed * 0.1 * np.arange(n_t)[None, :]
    sd, sdd = np.full((1, n_t), speed), np.zeros((1, n_t))
    kappa = kappa_row[None, :]
    factor = np.ones_like(kappa)
    ok = joint_feasible(0.0, DS, kappa, factor, np.array([np.inf]), s_rel, sd, sdd, np.full((1, n_t), 99.0),
                        2.0, 99.0, 99.0, rate, 0.5, window, 0.1)  # fmt: skip
    return bool(ok[0, 0])


def test_the_curvature_rate_is_judged_over_the_window():
    # A curvature step of 0.05 1/m spread over 1 m, driven at 5 m/s (0.2 s): 0.25 1/(m s) over
    # one step, 0.05 / 0.3 s = 0.167 over three.
    s = DS * np.arange(400)
    kappa = np.interp(s, [10.0, 11.0], [0.0, 0.05])
    assert not _one_candidate(kappa, 5.0, window=1, rate=0.2)
    assert _one_candidate(kappa, 5.0, window=3, rate=0.2)
    assert not _one_candidate(kappa, 5.0, window=3, rate=0.15)
    assert _one_candidate(kappa, 1.0, window=1, rate=0.2)  # slower, any window
