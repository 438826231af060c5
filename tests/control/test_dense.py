"""The compiled kernels' small dense linear algebra against numpy's BLAS and LAPACK."""

from __future__ import annotations

import numpy as np
import pytest

from avctl.control.dense import matmul, matvec, put, put2, solve, transpose


@pytest.mark.parametrize("seed", range(5))
def test_products_and_solves_match_numpy(seed):
    rng = np.random.default_rng(seed)
    a, b, x = rng.normal(size=(6, 4)), rng.normal(size=(4, 7)), rng.normal(size=4)
    np.testing.assert_allclose(matmul(a, b), a @ b, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(matmul(b.T, a.T), b.T @ a.T, rtol=1e-13, atol=1e-13)  # strided views
    np.testing.assert_allclose(matvec(a, x), a @ x, rtol=1e-13, atol=1e-13)
    m = rng.normal(size=(6, 6))
    rhs = rng.normal(size=(6, 3))
    np.testing.assert_allclose(solve(m, rhs), np.linalg.solve(m, rhs), rtol=1e-9, atol=1e-11)


def test_solve_pivots_past_a_zero_on_the_diagonal():
    # Without row exchanges the first step divides by zero.
    m = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]])
    rhs = np.array([[1.0], [2.0], [3.0]])
    np.testing.assert_allclose(solve(m, rhs), np.linalg.solve(m, rhs), rtol=1e-12)


def test_copies_into_slices_and_transposes_are_numpys():
    rng = np.random.default_rng(7)
    a, v = rng.normal(size=(3, 4)), rng.normal(size=3)
    dst, want = np.zeros((6, 7)), np.zeros((6, 7))
    put2(dst, a, 2, 1)
    want[2:5, 1:5] = a
    np.testing.assert_array_equal(dst, want)
    row, want_row = np.zeros(8), np.zeros(8)
    put(row, v, 4)
    want_row[4:7] = v
    np.testing.assert_array_equal(row, want_row)
    np.testing.assert_array_equal(transpose(a), a.T)
