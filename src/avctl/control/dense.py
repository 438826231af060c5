"""Small dense linear algebra for the compiled kernels (matrices of a few to a few tens of rows).

Plain loops instead of numba's ``@``, ``np.linalg.inv`` and ``np.linalg.solve``: at these sizes
they run as fast as the BLAS and LAPACK calls, and they compile in a third of the time (numba
builds each BLAS product's shape checks and error messages anew for every array layout: measured,
5-7 s of a first run's 20 s of compilation). For the same reason arrays are copied into slices
by :func:`put` and :func:`put2`, not by slice assignment: numba compiles an array-to-slice
assignment's broadcasting and its shape-mismatch message for each layout (measured: 3.4 s of a
first compile for one small kernel).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def matmul(a, b):  # type: ignore[no-untyped-def]
    """``a @ b`` for 2-D ``a`` (n x m) and ``b`` (m x p)."""
    n, m, p = a.shape[0], a.shape[1], b.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            aik = a[i, k]
            for j in range(p):
                out[i, j] += aik * b[k, j]
    return out


@njit(cache=True)
def matvec(a, x):  # type: ignore[no-untyped-def]
    """``a @ x`` for 2-D ``a`` (n x m) and 1-D ``x`` (m)."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        s = 0.0
        for k in range(a.shape[1]):
            s += a[i, k] * x[k]
        out[i] = s
    return out


@njit(cache=True)
def solve(a, b):  # type: ignore[no-untyped-def]
    """``X`` with ``a X = b`` for square ``a`` and 2-D ``b``: Gaussian elimination with partial
    pivoting (LAPACK's gesv, unblocked). A singular ``a`` gives non-finite entries."""
    n = a.shape[0]
    lu = a.copy()
    x = b.copy()
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(lu[r, c]) > abs(lu[p, c]):
                p = r
        if p != c:
            for j in range(n):
                lu[c, j], lu[p, j] = lu[p, j], lu[c, j]
            for j in range(x.shape[1]):
                x[c, j], x[p, j] = x[p, j], x[c, j]
        for r in range(c + 1, n):
            factor = lu[r, c] / lu[c, c]
            for j in range(c, n):
                lu[r, j] -= factor * lu[c, j]
            for j in range(x.shape[1]):
                x[r, j] -= factor * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(x.shape[1]):
            s = x[c, j]
            for k in range(c + 1, n):
                s -= lu[c, k] * x[k, j]
            x[c, j] = s / lu[c, c]
    return x


@njit(cache=True)
def put(dst, src, at):  # type: ignore[no-untyped-def]
    """``dst[at : at + len(src)] = src`` for 1-D arrays."""
    for i in range(src.shape[0]):
        dst[at + i] = src[i]


@njit(cache=True)
def put2(dst, src, row, col):  # type: ignore[no-untyped-def]
    """``dst[row : row + n, col : col + m] = src`` for a 2-D ``src`` (n x m)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[row + i, col + j] = src[i, j]


@njit(cache=True)
def transpose(a):  # type: ignore[no-untyped-def]
    """``a.T`` as a new C-ordered array (a transposed view would compile every kernel it meets
    once more, for its layout)."""
    out = np.empty((a.shape[1], a.shape[0]))
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[j, i] = a[i, j]
    return out
