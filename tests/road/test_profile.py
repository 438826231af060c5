"""Profiles: the scalar lookup the loop uses is numpy's interpolation, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.errors import ScenarioError
from avctl.road.profile import Profile


@pytest.mark.parametrize("seed", range(5))
def test_a_scalar_lookup_is_np_interp_exactly(seed):
    rng = np.random.default_rng(seed)
    knots = np.cumsum(rng.uniform(0.1, 5.0, 20))
    values = rng.normal(size=20)
    profile = Profile(knots, values)
    queries = np.concatenate([rng.uniform(knots[0] - 3, knots[-1] + 3, 200), knots])
    got = [profile(float(q)) for q in queries]
    np.testing.assert_array_equal(got, np.interp(queries, knots, values))
    np.testing.assert_array_equal(profile(queries), np.interp(queries, knots, values))  # arrays as before


def test_knots_must_increase():
    with pytest.raises(ScenarioError, match="increase strictly"):
        Profile(np.array([0.0, 1.0, 1.0]), np.array([1.0, 2.0, 3.0]))
