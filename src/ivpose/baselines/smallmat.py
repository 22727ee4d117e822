"""Small dense matrix kernels for the filters (Numba), written out by loops.

For 3x3 to 12x12 matrices, Numba's ``@`` (one BLAS call each), its literal
arrays and the temporaries of array expressions cost several times the
arithmetic itself, and the EKF and its smoother run these ~10^5 times per
flight; ``np.linalg.solve`` brings LAPACK glue code that each process pays
to load. Plain float arithmetic (these are estimates, not enclosures).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` by loops."""
    n, m = A.shape
    p = B.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True)
def mm_t(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B.T`` by loops."""
    n, m = A.shape
    p = B.shape[0]
    out = np.empty((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[j, k]
            out[i, j] = s
    return out


@njit(cache=True)
def mm6(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for 6x6 matrices (fixed trip counts: unrolled by the compiler)."""
    out = np.zeros((6, 6))
    for i in range(6):
        for k in range(6):
            a = A[i, k]
            for j in range(6):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True)
def sandwich6(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``A P A^T`` for 6x6 matrices."""
    AP = mm6(A, P)
    out = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += AP[i, k] * A[j, k]
            out[i, j] = s
    return out


@njit(cache=True)
def mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``A @ v`` by loops."""
    n, m = A.shape
    out = np.empty(n)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i, k] * v[k]
        out[i] = s
    return out


@njit(cache=True)
def sandwich(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``A P A^T``."""
    return mm_t(mm(A, P), A)


@njit(cache=True, error_model="numpy")
def solve(A: np.ndarray, B: np.ndarray) -> tuple[bool, np.ndarray]:
    """``X`` with ``A X = B`` by LU with partial pivoting; ``ok`` False when ``A`` is singular.

    By hand rather than ``np.linalg.solve``: in Numba that brings LAPACK glue
    code that costs each process ~25 ms to load per compiled use, for
    systems of at most 12 unknowns here. Singular as in LAPACK's ``gesv``: a
    zero pivot column.
    """
    n, p = A.shape[0], B.shape[1]
    LU = np.empty((n, n))
    LU[:] = A
    X = np.empty((n, p))
    X[:] = B
    for k in range(n):
        piv, big = k, abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                piv, big = i, abs(LU[i, k])
        if big == 0.0:
            return False, X
        if piv != k:
            for j in range(n):
                LU[k, j], LU[piv, j] = LU[piv, j], LU[k, j]
            for j in range(p):
                X[k, j], X[piv, j] = X[piv, j], X[k, j]
        for i in range(k + 1, n):
            m = LU[i, k] / LU[k, k]
            for j in range(k + 1, n):
                LU[i, j] -= m * LU[k, j]
            for j in range(p):
                X[i, j] -= m * X[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(p):
            v = X[k, j]
            for c in range(k + 1, n):
                v -= LU[k, c] * X[c, j]
            X[k, j] = v / LU[k, k]
    return True, X
