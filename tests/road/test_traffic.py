"""A road user's state at any time: the last recorded state at or before it, within its span."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.road.traffic import RoadUser, Traffic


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


def _mixed_traffic(rng: np.random.Generator, dt: float, live: bool) -> tuple[Traffic, list[RoadUser]]:
    users = []
    for uid in range(30):
        kind = rng.integers(0, 5)
        if kind == 0:  # static
            users.append(RoadUser(uid, "parkedVehicle", 4.5, 1.8, np.array([0.0]), *rng.normal(size=(2, 1)),
                                  np.zeros(1), np.zeros(1)))  # fmt: skip
            continue
        k0, n = int(rng.integers(-3, 40)), int(rng.integers(1, 50))
        t_s = dt * np.arange(k0, k0 + n)
        if kind == 1:  # off the grid: an uneven recording, or another step
            t_s = np.sort(rng.uniform(0.0, 5.0, n)) if rng.random() < 0.5 else 0.3 * np.arange(n) + 0.05
        x = rng.normal(size=n)
        if kind == 2:  # not there for a while (NaN states)
            x[rng.random(n) < 0.3] = np.nan
        users.append(RoadUser(uid, "car", 4.5, 1.8, t_s, x, *rng.normal(size=(3, n))))
    live_ids = frozenset(u.id for u in users[::7]) if live else frozenset()
    return Traffic(tuple(users), None, live_ids), users


@pytest.mark.parametrize("dt", [0.04, 0.1, 0.2])
@pytest.mark.parametrize("live", [False, True])
def test_the_traffic_snapshot_is_every_users_own_state(dt, live):
    # The table that reads recorded road users at once gives, in the traffic's order, what each
    # user's own state gives: statics at all times, NaN states absent, off-grid users and
    # co-simulated ones (written as the run goes) read one by one.
    rng = np.random.default_rng(int(100 * dt) + live)
    traffic, users = _mixed_traffic(rng, dt, live)
    times = [*(dt * np.arange(-10, 120)), *rng.uniform(-1.0, 6.0, 200), *users[3].t_s]
    for t in times:
        want = [(u, u.state(float(t))) for u in users]
        want = [(u, s) for u, s in want if s is not None]
        got = traffic.at(float(t))
        assert [u.id for u, _ in got] == [u.id for u, _ in want], t
        for (_, s_got), (_, s_want) in zip(got, want, strict=True):
            assert s_got == pytest.approx(s_want, abs=1e-12, nan_ok=True)
    if live:  # a co-simulated user's states, written after the first read, are read
        u = users[0]
        traffic.at(0.0)
        u.x_m[:] = 42.0
        t = float(u.t_s[-1])
        assert any(s[0] == 42.0 for v, s in traffic.at(t) if v is u) or u.state(t) is None


def test_a_recording_that_repeats_a_time_or_lists_it_out_of_order_is_read_in_time_order():
    # A prediction that starts at the initial state's step repeats it; states out of order. The
    # first of each time is kept (the initial state, as commonroad-io's state_at_time gives it).
    t = np.array([0.0, 0.0, 0.1, 0.3, 0.2, 0.4])
    x = np.array([0.0, 9.0, 1.0, 3.0, 2.0, 4.0])
    u = RoadUser(1, "car", 4.5, 1.8, t, x, np.zeros(6), np.zeros(6), np.ones(6))
    np.testing.assert_array_equal(u.t_s, [0.0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(u.x_m, [0.0, 1.0, 2.0, 3.0, 4.0])
    assert u.state(0.25)[0] == 2.0
    from avctl.planning.prediction import RecordedFutures

    futures = RecordedFutures(Traffic((u,))).over(0.0, 5, 0.1)
    np.testing.assert_allclose(futures.x_m[0], [0.0, 1.0, 2.0, 3.0, 4.0])
