"""The cornering-stiffness RLS."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.control.estimation import RLSSettings, StiffnessRLS


def feed(rls, cf, cr, n, rng, noise_force=0.0, noise_alpha=0.0, amplitude=0.03):
    for _ in range(n):
        af, ar = rng.uniform(-amplitude, amplitude, 2)
        fyf = 2 * cf * af + rng.normal(0, noise_force) if noise_force else 2 * cf * af
        fyr = 2 * cr * ar + rng.normal(0, noise_force) if noise_force else 2 * cr * ar
        rls.update(
            fyf,
            fyr,
            af + rng.normal(0, noise_alpha) if noise_alpha else af,
            ar + rng.normal(0, noise_alpha) if noise_alpha else ar,
        )


def test_converges_to_true_stiffness():
    rng = np.random.default_rng(0)
    rls = StiffnessRLS(40000.0, 40000.0)
    feed(rls, 80000.0, 65000.0, 200, rng)
    assert rls.cf == pytest.approx(80000.0, rel=0.02)
    assert rls.cr == pytest.approx(65000.0, rel=0.02)


def test_tracks_a_step_change():
    rng = np.random.default_rng(1)
    rls = StiffnessRLS(80000.0, 65000.0)
    feed(rls, 80000.0, 65000.0, 200, rng)
    feed(rls, 50000.0, 45000.0, 300, rng)  # a wet patch: 30 s at 10 Hz
    assert rls.cf == pytest.approx(50000.0, rel=0.02)
    assert rls.cr == pytest.approx(45000.0, rel=0.02)


def test_stays_put_without_excitation():
    rng = np.random.default_rng(2)
    rls = StiffnessRLS(80000.0, 65000.0)
    feed(rls, 80000.0, 65000.0, 100, rng)
    before = (rls.cf, rls.cr)
    # Straight driving: slip angles inside the dead zone, forces that are pure noise.
    for _ in range(2000):
        rls.update(rng.normal(0, 200), rng.normal(0, 200), rng.normal(0, 0.001), rng.normal(0, 0.001))
    assert (rls.cf, rls.cr) == before


def test_tolerates_measurement_noise():
    rng = np.random.default_rng(3)
    rls = StiffnessRLS(40000.0, 40000.0)
    feed(rls, 80000.0, 65000.0, 600, rng, noise_force=50.0, noise_alpha=0.0005)
    assert rls.cf == pytest.approx(80000.0, rel=0.05)
    assert rls.cr == pytest.approx(65000.0, rel=0.05)


def test_bounds_and_disable():
    rls = StiffnessRLS(80000.0, 65000.0, RLSSettings(stiffness_max_n_rad=100000.0))
    rng = np.random.default_rng(4)
    feed(rls, 500000.0, 500000.0, 100, rng)
    assert rls.cf == 100000.0 and rls.cr == 100000.0
    off = StiffnessRLS(80000.0, 65000.0, RLSSettings(enabled=False))
    feed(off, 50000.0, 50000.0, 100, rng)
    assert (off.cf, off.cr) == (80000.0, 65000.0)
    with pytest.raises(ValueError, match="forgetting_factor"):
        RLSSettings(forgetting_factor=1.5)
