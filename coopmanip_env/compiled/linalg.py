"""Small dense linear algebra (compiled): 3-vectors, 3x3 and 4x4 matrices, small solves.

Array forms (``mm``, ``mv``, ``inv3``, ``eigh4``, ``gauss_solve_into``, ...) and tuple forms for
the innermost loops (``mat3_tuple``, ``mat3_mul``, ``mat3_transpose``: a 3x3 matrix as a row-major 9-tuple, which
numba keeps in registers). ``skew(a) @ b == np.cross(a, b)``.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline


@njit
def skew(a: np.ndarray) -> np.ndarray:
    """(3,) -> (3, 3) matrix with ``skew(a) @ b = a x b``."""
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@njit
def cross_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out <- a x b`` for (3,) vectors (out must not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (allocation-light, numba friendly)."""
    out = np.empty(3)
    cross_into(a, b, out)
    return out


@njit
def mm_into(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """``C <- A @ B`` by loops, into a preallocated C (must not alias A or B)."""
    n, k = A.shape
    m = B.shape[1]
    for i in range(n):
        for j in range(m):
            C[i, j] = 0.0
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[l, j]


@njit
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Small dense product A @ B by loops (numba's ``@`` calls BLAS, slow for 3x3 and 6x6)."""
    C = np.empty((A.shape[0], B.shape[1]))
    mm_into(A, B, C)
    return C


@njit
def mv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """``y <- A @ x`` by loops, into a preallocated y (must not alias x)."""
    n, k = A.shape
    for i in range(n):
        s = 0.0
        for l in range(k):
            s += A[i, l] * x[l]
        y[i] = s


@njit
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A @ x by loops."""
    y = np.empty(A.shape[0])
    mv_into(A, x, y)
    return y


@njit
def mtv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """``y <- A.T @ x`` by loops, into a preallocated y (must not alias x)."""
    n, k = A.shape
    for i in range(k):
        y[i] = 0.0
    for l in range(n):
        xl = x[l]
        for i in range(k):
            y[i] += A[l, i] * xl


@njit
def mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A.T @ x by loops."""
    y = np.empty(A.shape[1])
    mtv_into(A, x, y)
    return y


@njit
def inv3(A: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix by cofactors."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    co0 = e * i - f * h
    co1 = f * g - d * i
    co2 = d * h - e * g
    det = a * co0 + b * co1 + c * co2
    out = np.empty((3, 3))
    out[0, 0] = co0 / det
    out[1, 0] = co1 / det
    out[2, 0] = co2 / det
    out[0, 1] = (c * h - b * i) / det
    out[1, 1] = (a * i - c * g) / det
    out[2, 1] = (b * g - a * h) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 2] = (c * d - a * f) / det
    out[2, 2] = (a * e - b * d) / det
    return out


#: Jacobi sweeps of :func:`eigh4_into` before it gives up (a 4x4 converges in ~4-6).
_JACOBI_SWEEPS = 50


@njit
def eigh4_inplace(M: np.ndarray, w: np.ndarray, V: np.ndarray, d: np.ndarray, want_vectors: bool) -> None:
    """:func:`eigh4_into` on a matrix that may be destroyed, with caller-provided scratch.

    ``M`` (4, 4): its upper triangle (diagonal included) is read and overwritten (the lower
    triangle is neither read nor written); ``d`` (8,): scratch; ``w``, ``V`` as in
    :func:`eigh4_into`. No allocation (the hot-path form).
    """
    for i in range(4):
        for j in range(4):
            V[i, j] = 1.0 if i == j else 0.0
    d0, d1, d2, d3 = M[0, 0], M[1, 1], M[2, 2], M[3, 3]
    # d[0:4]: the current diagonal, d[4:8]: the updates z accumulated over a sweep
    d[0], d[1], d[2], d[3] = d0, d1, d2, d3
    bsum0, bsum1, bsum2, bsum3 = d0, d1, d2, d3
    for sweep in range(_JACOBI_SWEEPS):
        off = abs(M[0, 1]) + abs(M[0, 2]) + abs(M[0, 3]) + abs(M[1, 2]) + abs(M[1, 3]) + abs(M[2, 3])
        if off == 0.0:
            break
        tresh = 0.2 * off / 16.0 if sweep < 3 else 0.0
        for k in range(4):
            d[4 + k] = 0.0
        for p in range(3):
            for q in range(p + 1, 4):
                apq = M[p, q]
                g = 100.0 * abs(apq)
                if sweep > 3 and abs(d[p]) + g == abs(d[p]) and abs(d[q]) + g == abs(d[q]):
                    M[p, q] = 0.0
                elif abs(apq) > tresh:
                    h = d[q] - d[p]
                    if abs(h) + g == abs(h):
                        t = apq / h
                    else:
                        theta = 0.5 * h / apq
                        t = 1.0 / (abs(theta) + np.sqrt(1.0 + theta * theta))
                        if theta < 0.0:
                            t = -t
                    c = 1.0 / np.sqrt(1.0 + t * t)
                    s = t * c
                    tau = s / (1.0 + c)
                    h = t * apq
                    d[4 + p] -= h
                    d[4 + q] += h
                    d[p] -= h
                    d[q] += h
                    M[p, q] = 0.0
                    for j in range(p):
                        g1 = M[j, p]
                        h1 = M[j, q]
                        M[j, p] = g1 - s * (h1 + g1 * tau)
                        M[j, q] = h1 + s * (g1 - h1 * tau)
                    for j in range(p + 1, q):
                        g1 = M[p, j]
                        h1 = M[j, q]
                        M[p, j] = g1 - s * (h1 + g1 * tau)
                        M[j, q] = h1 + s * (g1 - h1 * tau)
                    for j in range(q + 1, 4):
                        g1 = M[p, j]
                        h1 = M[q, j]
                        M[p, j] = g1 - s * (h1 + g1 * tau)
                        M[q, j] = h1 + s * (g1 - h1 * tau)
                    if want_vectors:
                        for j in range(4):
                            g1 = V[j, p]
                            h1 = V[j, q]
                            V[j, p] = g1 - s * (h1 + g1 * tau)
                            V[j, q] = h1 + s * (g1 - h1 * tau)
        bsum0 += d[4]
        bsum1 += d[5]
        bsum2 += d[6]
        bsum3 += d[7]
        d[0], d[1], d[2], d[3] = bsum0, bsum1, bsum2, bsum3
    # ascending order (insertion sort of 4, columns of V along)
    for i in range(4):
        w[i] = d[i]
    for i in range(1, 4):
        j = i
        while j > 0 and w[j - 1] > w[j]:
            w[j - 1], w[j] = w[j], w[j - 1]
            if want_vectors:
                for r in range(4):
                    V[r, j - 1], V[r, j] = V[r, j], V[r, j - 1]
            j -= 1


@njit
def eigh4_into(A: np.ndarray, w: np.ndarray, V: np.ndarray, want_vectors: bool) -> None:
    """Eigendecomposition of a symmetric 4x4 matrix (cyclic Jacobi).

    Reads the upper triangle of ``A`` (4, 4) (not modified); writes the eigenvalues in ascending
    order into ``w`` (4,) and, if ``want_vectors``, the orthonormal eigenvectors as the columns
    of ``V`` (4, 4), as ``np.linalg.eigh`` (``A V = V diag(w)``); V is scratch otherwise. Each
    rotation annihilates one off-diagonal entry (the stable form of Numerical Recipes
    ``jacobi``); the sweeps stop when the off-diagonal part is zero to working precision, where
    the eigenvalues are accurate to a few ulps of ``||A||`` (like LAPACK's). The work is done by
    :func:`eigh4_inplace` on a copy of the upper triangle.
    """
    M = np.empty((4, 4))
    for i in range(4):
        for j in range(i, 4):
            M[i, j] = A[i, j]
    eigh4_inplace(M, w, V, np.empty(8), want_vectors)


@njit
def eigh4(A: np.ndarray) -> tuple:
    """(w (4,), V (4, 4)) of a symmetric 4x4 matrix: :func:`eigh4_into`, as ``np.linalg.eigh``."""
    w = np.empty(4)
    V = np.empty((4, 4))
    eigh4_into(A, w, V, True)
    return w, V


@njit
def eigvalsh4(A: np.ndarray) -> np.ndarray:
    """Eigenvalues (4,) ascending of a symmetric 4x4 matrix (:func:`eigh4_into` without vectors)."""
    w = np.empty(4)
    eigh4_into(A, w, np.empty((4, 4)), False)
    return w


@njit
def gauss_solve_into(A: np.ndarray, B: np.ndarray) -> bool:
    """Solve ``A X = B`` in place for a small square A (n, n) and several right-hand sides B
    (n, m): partial pivoting, A is overwritten by its LU factors and B by X. No allocation.

    The elimination applied to B row by row is the forward substitution of an LU solve, so each
    column gets exactly the arithmetic of "factor, then solve" (the one LU of this module; one
    pass serves all m columns). Returns False (A, B partly overwritten) if A is singular (a
    zero pivot).
    """
    n = A.shape[0]
    m = B.shape[1]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            for j in range(m):
                B[k, j], B[p, j] = B[p, j], B[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            A[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
                for j in range(m):
                    B[i, j] -= f * B[k, j]
    # back substitution, row by row across all columns (the columns' dependency chains are
    # independent, so their divisions overlap; each column's arithmetic is unchanged)
    for i in range(n - 1, -1, -1):
        for c in range(m):
            s = B[i, c]
            for j in range(i + 1, n):
                s -= A[i, j] * B[j, c]
            B[i, c] = s / A[i, i]
    return True


@njit
def solve_small(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(A, b)`` for a small square A (n, n) and b (n,) by LU with partial
    pivoting (no LAPACK call); raises ``np.linalg.LinAlgError`` if A is singular."""
    n = A.shape[0]
    LU = A.copy()
    x = np.empty((n, 1))
    for i in range(n):
        x[i, 0] = b[i]
    if not gauss_solve_into(LU, x):
        raise np.linalg.LinAlgError("Matrix is singular.")
    return x[:, 0].copy()


@njit_inline
def mat3_tuple(R: np.ndarray) -> tuple:
    """A (3, 3) matrix as a row-major 9-tuple."""
    return R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]


@njit_inline
def mat3_mul(A: tuple, B: tuple) -> tuple:
    """Product of two 3x3 matrices given as row-major 9-tuples (the order of :func:`mm`)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B
    return (
        a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
        a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
        a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22,
    )


@njit_inline
def mat3_transpose(A: tuple) -> tuple:
    """Transpose of a 3x3 matrix given as a row-major 9-tuple."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    return a00, a10, a20, a01, a11, a21, a02, a12, a22
