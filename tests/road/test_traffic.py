"""A road user's state at any time: the last recorded state at or before it, within its span."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.road.traffic import RoadUser


def _by_bisection(t_s: np.ndarray, t: float) -> float | None:
    if t < t_s[0] - 1e-9 or t > t_s[-1] + 1e-9:
        return None
    return float(max(min(int(np.searchsorted(t_s, t + 1e-9)) - 1, t_s.size - 1), 0))


@pytest.mark.parametrize("dt", [0.02, 0.04, 0.072, 0.1, 0.2, 0.25, 0.426, 0.5])
@pytest.mark.parametrize("even", [True, False])
def test_the_state_is_the_last_at_or_before_the_time(dt, even):
    # Even grids (as a scenario records them, from any step on) are read by arithmetic, others by
    # bisection: the same state either way, at the states' own times too.
    rng = np.random.default_rng(int(dt * 1000))
    for _ in range(20):
        k0, n = int(rng.integers(-5, 20)), int(rng.integers(2, 60))
        t_s = np.array([(k - 3) * dt for k in range(k0, k0 + n)])
        if not even:
            t_s = np.sort(rng.uniform(0.0, 5.0, n))
        user = RoadUser(1, "car", 4.5, 1.8, t_s, np.arange(float(n)), np.zeros(n), np.zeros(n), np.zeros(n))
        times = [*t_s, *rng.uniform(t_s[0] - 1.0, t_s[-1] + 1.0, 100), *(0.1 * np.arange(-20, 200))]
        for t in times:
            state = user.state(float(t))
            assert (None if state is None else state[0]) == _by_bisection(t_s, float(t)), (t_s, t)
